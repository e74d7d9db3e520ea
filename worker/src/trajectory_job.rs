//! A stage-2 job of a trajectory dataset: each demo recorded frame by frame
//! (the robot's state, the expert's next joint targets and suction, the three
//! camera views at the job file's resolution, as PNGs or as H.264 access
//! units) into one Parquet shard whose episodes and frames are counted from
//! its own start; the coordinator renumbers them into the dataset and muxes
//! the access units into its videos (`leap_dataset::trajectory::reindex`).
//!
//! As for one-frame demos, simulation and encoding are two threads: demo k's
//! frames are drawn and encoded while demo k+1 simulates, and rows come in
//! the demos' order, so the bytes are those of one thread.

use std::collections::BTreeMap;
use std::sync::mpsc;

use anyhow::Context;
use leap_common::ids::TransitionId;
use leap_common::jobs::Job;
use leap_dataset::schema::CameraImages;
use leap_dataset::schema::{CAMERAS, colour_key, depth_key};
use leap_dataset::shard::{ShardInfo, sha256_hex};
use leap_dataset::stats::Moments;
use leap_dataset::trajectory::{self, FrameRow, Layout};
use leap_protocol::messages::{JobOutput, JobReport};
use leap_sim::h264::EpisodeVideo;
use leap_sim::pose::PoseDict;
use leap_sim::profile::{self, Stage};
use leap_sim::render::{self, Camera, Image};
use leap_sim::trajectory::{Frame, actions, state};

use crate::camera_encoding;
use crate::run_job::{Abandoned, JobContext, StateConfigs, book_demo, start_scene};

// The keyframe interval the dataset's metadata states is the encoder's.
const _: () = assert!(leap_sim::h264::KEYFRAME_INTERVAL == leap_dataset::video::KEYFRAME_INTERVAL);

/// One simulated demo, waiting for its frames to be drawn.
struct Simulated {
    start: PoseDict,
    frames: Vec<Frame>,
    task_index: i64,
}

/// Stage 2 of a trajectory dataset: one shard of `count` demos of `seed`
/// from transition `first` on.
pub fn demos(
    ctx: &JobContext<'_>,
    job: &Job,
    configs: Option<&StateConfigs>,
    seed: u64,
    first: u32,
    count: u32,
    first_episode: u64,
) -> anyhow::Result<JobOutput> {
    let spec = ctx.spec;
    let random = configs.is_none();
    let steps_per_frame = spec.steps_per_frame();
    let [w, h] = spec.resolution.map(|v| v as usize);
    let cameras = render::ravens_cameras_at(w, h);
    let mut report = JobReport::empty(&job.id);
    let (to_draw, draw_queue) = mpsc::channel::<Simulated>();
    let profiled = profile::enabled();
    let drawn = std::thread::scope(|scope| -> anyhow::Result<Drawn> {
        let cameras = &cameras;
        let drawer = std::thread::Builder::new()
            .name("encode".into())
            .spawn_scoped(scope, move || {
                profile::enable(profiled);
                let mut drawn = Drawn::default();
                let mut views = Vec::new();
                let mut result = Ok(());
                for (episode, demo) in draw_queue.into_iter().enumerate() {
                    result = drawn.add(ctx, cameras, episode as i64, &demo, &mut views);
                    if result.is_err() {
                        // Dropping the queue stops the simulation's thread.
                        break;
                    }
                }
                (result.map(|()| drawn), profile::take())
            })?;
        let simulated = (|| -> anyhow::Result<()> {
            for (k, t) in (first..first + count).enumerate() {
                if (ctx.abandoned)() {
                    return Err(Abandoned::after(k as u64, u64::from(count), "demos").into());
                }
                let start = start_scene(ctx.sim, configs, seed, t)?;
                let world = ctx.sim.world(&start);
                let (outcome, frames) =
                    ctx.sim
                        .execute_recorded(TransitionId(t), world, steps_per_frame, !random)?;
                // The report numbers episodes as the build does; the rows
                // count them from the shard's first, and the coordinator
                // renumbers them into the dataset.
                let episode = (first_episode + k as u64) as i64;
                let task_index = book_demo(ctx, &mut report, random, seed, t, episode, &outcome);
                report.frames.push(frames.len() as u64);
                to_draw
                    .send(Simulated {
                        start,
                        frames,
                        task_index,
                    })
                    .context("the encoding thread stopped")?;
                (ctx.on_demo)();
            }
            Ok(())
        })();
        drop(to_draw);
        let (drawn, times) = drawer
            .join()
            .map_err(|_| anyhow::anyhow!("the encoding thread panicked"))?;
        profile::add(times);
        // The encoder's error first: it is why the simulation stopped.
        let drawn = drawn?;
        simulated?;
        Ok(drawn)
    })?;
    for episode in &drawn.stats {
        for (k, m) in episode {
            report.stats.entry(k.clone()).or_default().merge(m);
        }
    }
    report.episode_stats = drawn.stats;
    let layout = Layout::of(spec);
    let bytes = profile::time(Stage::Write, || trajectory::encode(&drawn.rows, layout))?;
    report.shard = Some(ShardInfo {
        path: job.output.clone(),
        rows: drawn.rows.len() as u64,
        bytes: bytes.len() as u64,
        sha256: sha256_hex(&bytes),
    });
    Ok(JobOutput::new(report, bytes))
}

/// The shard's frames as rows, and each episode's feature statistics.
#[derive(Default)]
struct Drawn {
    rows: Vec<FrameRow>,
    stats: Vec<BTreeMap<String, Moments>>,
}

impl Drawn {
    /// Draws and encodes every frame of one demo.
    fn add(
        &mut self,
        ctx: &JobContext<'_>,
        cameras: &[Camera],
        episode: i64,
        demo: &Simulated,
        views: &mut Vec<(&'static str, Image)>,
    ) -> anyhow::Result<()> {
        let sim = ctx.sim;
        let fps = ctx.spec.fps as f32;
        let layout = Layout::of(ctx.spec);
        let [w, h] = ctx.spec.resolution.map(|v| v as usize);
        // One encoder per camera and episode: each video episode is whole.
        let mut videos = Vec::new();
        if layout.video {
            for _ in CAMERAS {
                videos.push(EpisodeVideo::new(w, h, ctx.spec.fps)?);
            }
        }
        let mut stats: BTreeMap<String, Moments> = BTreeMap::new();
        for (k, (frame, action)) in demo.frames.iter().zip(actions(&demo.frames)).enumerate() {
            let poses = frame.poses(&sim.model, &demo.start);
            profile::time(Stage::Render, || {
                render::views_into(&sim.model, &poses, &frame.joints, cameras, views)
            });
            let images = profile::time(Stage::Encode, || {
                views
                    .iter()
                    .map(|(name, image)| encode_view(name, image, layout, &mut stats))
                    .collect()
            });
            let mut video = Vec::with_capacity(videos.len());
            for (camera, encoder) in CAMERAS.iter().zip(&mut videos) {
                let (_, image) = views
                    .iter()
                    .find(|(name, _)| name == camera)
                    .ok_or_else(|| anyhow::anyhow!("the {camera} camera drew no view"))?;
                video.push(profile::time(Stage::Encode, || encoder.encode(&image.rgb))?);
            }
            let state = state(frame);
            let action = action.vector();
            stats
                .entry("observation.state".into())
                .or_default()
                .add_vector(&state.map(f64::from));
            stats
                .entry("action".into())
                .or_default()
                .add_vector(&action.map(f64::from));
            self.rows.push(FrameRow {
                cameras: images,
                video,
                state,
                action,
                // Exact for the frame rates allowed (divisors of 480).
                timestamp: k as f32 / fps,
                frame_index: k as i64,
                episode_index: episode,
                index: self.rows.len() as i64,
                task_index: demo.task_index,
            });
        }
        self.stats.push(stats);
        Ok(())
    }
}

/// One view's PNGs (colour unless it goes to a video, depth if recorded)
/// and their statistics.
fn encode_view(
    name: &str,
    image: &Image,
    layout: Layout,
    stats: &mut BTreeMap<String, Moments>,
) -> CameraImages {
    let rgb_key = colour_key(name);
    let mut rgb = stats.remove(&rgb_key).unwrap_or_default();
    let mut depth = layout.depth.then(|| {
        let key = depth_key(name);
        let moments = stats.remove(&key).unwrap_or_default();
        (key, moments)
    });
    let images = camera_encoding::encode_camera_with(
        name,
        image,
        &mut rgb,
        depth.as_mut().map(|(_, moments)| moments),
        !layout.video,
    );
    stats.insert(rgb_key, rgb);
    if let Some((key, moments)) = depth {
        stats.insert(key, moments);
    }
    images
}
