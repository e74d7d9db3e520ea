//! The Ravens / CLIPort episode layout (`cliport/dataset.py`'s `RavensDataset`):
//! a folder per field (`color`, `depth`, `action`, `reward`, `info`), one
//! pickle per episode in each, named `{episode:06}-{seed}.pkl`, each a list
//! over the episode's steps. A step is `(obs, act, reward, info)`; the last
//! step has no action.
//!
//! A leap demo is one pick-and-place, so it becomes a two-step episode: the
//! observation and the action, then the end with its reward (1 on success).
//! leap records the views before a demo's action, not after, so the end step
//! repeats the first observation: CLIPort's language-conditioned agents read
//! only the first step's image and the goal text, and an image-goal agent
//! (which would read the end image) has nothing true to learn from here.

use crate::pickle::{Dtype, Py};

/// The field folders, in the order [`Episode::fields`] returns them.
pub const FIELDS: [&str; 5] = ["color", "depth", "action", "reward", "info"];

/// One exported demo: its camera views and what the Ravens loaders read.
pub struct Episode {
    /// Scene seed (part of the file name, as Ravens parses it).
    pub seed: i64,
    /// The language goal (`info['lang_goal']`).
    pub goal: String,
    /// Pick then place, each position + quaternion `[x, y, z, w]`.
    pub action: [f32; crate::schema::ACTION_LEN],
    /// Views, in [`crate::schema::CAMERAS`] order (Ravens' front, left, right).
    pub views: Vec<View>,
    /// Whether the expert reached the target state (reward 1 at the end).
    pub success: bool,
    /// leap's own fields, added to each step's `info` after `lang_goal`.
    pub extra_info: Vec<(&'static str, Py)>,
}

/// One camera's view: RGB bytes and depth in metres, row-major.
pub struct View {
    /// Rows.
    pub height: usize,
    /// Columns.
    pub width: usize,
    /// `height * width * 3` bytes.
    pub rgb: Vec<u8>,
    /// `height * width` metres along the optical axis.
    pub depth: Vec<f32>,
}

/// Steps of an exported episode: the action's, then the end.
const STEPS: usize = 2;

impl Episode {
    /// The file name of episode number `index` in every field folder.
    pub fn file_name(&self, index: usize) -> String {
        format!("{index:06}-{}.pkl", self.seed)
    }

    /// The five field values, in [`FIELDS`] order; `Err` if the views differ
    /// in size or hold the wrong number of bytes.
    pub fn fields(&self) -> Result<[Py; 5], String> {
        let Some(first) = self.views.first() else {
            return Err("a Ravens episode needs camera views; this demo has none".into());
        };
        let (h, w) = (first.height, first.width);
        let mut color = Vec::with_capacity(STEPS * self.views.len() * h * w * 3);
        let mut depth = Vec::with_capacity(STEPS * self.views.len() * h * w * 4);
        for _ in 0..STEPS {
            for v in &self.views {
                if (v.height, v.width) != (h, w)
                    || v.rgb.len() != h * w * 3
                    || v.depth.len() != h * w
                {
                    return Err(format!(
                        "camera views differ in size ({}x{} against {h}x{w}) or hold the wrong number of pixels",
                        v.height, v.width
                    ));
                }
                color.extend_from_slice(&v.rgb);
                depth.extend(v.depth.iter().flat_map(|d| d.to_le_bytes()));
            }
        }
        let n = self.views.len();
        let color = Py::Array {
            dtype: Dtype::U8,
            shape: vec![STEPS, n, h, w, 3],
            data: color,
        };
        let depth = Py::Array {
            dtype: Dtype::F32,
            shape: vec![STEPS, n, h, w],
            data: depth,
        };
        let pose = |at: usize| {
            let floats = |r: std::ops::Range<usize>| {
                Py::Tuple(
                    self.action[r]
                        .iter()
                        .map(|&v| Py::Float(f64::from(v)))
                        .collect(),
                )
            };
            Py::Tuple(vec![floats(at..at + 3), floats(at + 3..at + 7)])
        };
        let act = Py::dict([("pose0", pose(0)), ("pose1", pose(7))]);
        let reward = if self.success { 1.0 } else { 0.0 };
        let mut info = vec![(Py::str("lang_goal"), Py::str(&self.goal))];
        info.extend(
            self.extra_info
                .iter()
                .map(|(k, v)| (Py::str(*k), v.clone())),
        );
        let info = Py::Dict(info);
        Ok([
            color,
            depth,
            Py::List(vec![act, Py::None]),
            Py::List(vec![Py::Float(0.0), Py::Float(reward)]),
            Py::List(vec![info.clone(), info]),
        ])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn episode(views: Vec<View>) -> Episode {
        let mut action = [0.0; crate::schema::ACTION_LEN];
        for (i, a) in action.iter_mut().enumerate() {
            *a = i as f32;
        }
        Episode {
            seed: 7,
            goal: "move the ring".into(),
            action,
            views,
            success: true,
            extra_info: vec![("transition", Py::Int(3))],
        }
    }

    fn view(value: u8) -> View {
        View {
            height: 2,
            width: 3,
            rgb: vec![value; 18],
            depth: vec![0.5; 6],
        }
    }

    #[test]
    fn a_demo_is_a_two_step_episode_with_the_action_first() {
        let e = episode(vec![view(1), view(2), view(3)]);
        assert_eq!(e.file_name(12), "000012-7.pkl");
        let [color, depth, action, reward, info] = e.fields().unwrap();
        let Py::Array { shape, data, .. } = color else {
            panic!("colour is not an array")
        };
        assert_eq!(shape, [2, 3, 2, 3, 3]);
        // Step 1 repeats step 0, camera by camera.
        assert_eq!(data[..54], data[54..]);
        assert_eq!(data[18], 2);
        let Py::Array { shape, data, .. } = depth else {
            panic!("depth is not an array")
        };
        assert_eq!(shape, [2, 3, 2, 3]);
        assert_eq!(data[..4], 0.5f32.to_le_bytes());
        let Py::List(steps) = action else {
            panic!("actions are not a list")
        };
        assert_eq!(steps[1], Py::None);
        let Py::Dict(poses) = &steps[0] else {
            panic!("an action is not a dict")
        };
        assert_eq!(poses[1].0, Py::str("pose1"));
        assert_eq!(
            poses[1].1,
            Py::Tuple(vec![
                Py::Tuple(vec![Py::Float(7.0), Py::Float(8.0), Py::Float(9.0)]),
                Py::Tuple((10..14).map(|v| Py::Float(f64::from(v))).collect()),
            ])
        );
        assert_eq!(reward, Py::List(vec![Py::Float(0.0), Py::Float(1.0)]));
        let Py::List(infos) = info else {
            panic!("infos are not a list")
        };
        assert_eq!(
            infos[0],
            Py::Dict(vec![
                (Py::str("lang_goal"), Py::str("move the ring")),
                (Py::str("transition"), Py::Int(3)),
            ])
        );
    }

    #[test]
    fn a_failed_demo_ends_without_reward_and_views_must_agree() {
        let mut e = episode(vec![view(1)]);
        e.success = false;
        let [_, _, _, reward, _] = e.fields().unwrap();
        assert_eq!(reward, Py::List(vec![Py::Float(0.0), Py::Float(0.0)]));
        let mut small = view(2);
        small.rgb.pop();
        assert!(episode(vec![view(1), small]).fields().is_err());
        assert!(episode(vec![]).fields().unwrap_err().contains("no"));
    }
}
