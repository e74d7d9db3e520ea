//! Poses and the pose dictionary: the paper's persistent state configuration
//! `F_s = {entity -> get_object_pose(id_e)}`, from which a scene is rebuilt exactly.

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// A rigid pose: position (metres) and unit quaternion `[x, y, z, w]`.
///
/// Values are the simulator's f32 numbers widened to f64, so a round trip through
/// the dictionary rebuilds bit-identical bodies.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position, metres.
    pub position: [f64; 3],
    /// Orientation as `[x, y, z, w]`.
    pub quaternion: [f64; 4],
}

/// An isometry as the f32 pose the simulator (parry, rapier) holds.
pub fn parry_of(iso: &Isometry3<f64>) -> parry3d::math::Pose {
    Pose::from_isometry(iso).to_parry()
}

impl Pose {
    /// As the f32 pose the simulator (parry, rapier) holds.
    pub fn to_parry(&self) -> parry3d::math::Pose {
        let [x, y, z, w] = self.quaternion.map(|v| v as f32);
        parry3d::math::Pose::from_parts(
            parry3d::math::Vector::new(
                self.position[0] as f32,
                self.position[1] as f32,
                self.position[2] as f32,
            ),
            parry3d::math::Rot3::from_xyzw(x, y, z, w),
        )
    }

    /// From a nalgebra isometry.
    pub fn from_isometry(iso: &Isometry3<f64>) -> Pose {
        let q = iso.rotation.quaternion();
        Pose {
            position: [iso.translation.x, iso.translation.y, iso.translation.z],
            quaternion: [q.i, q.j, q.k, q.w],
        }
    }

    /// As a nalgebra isometry.
    pub fn isometry(&self) -> Isometry3<f64> {
        let [x, y, z, w] = self.quaternion;
        Isometry3::from_parts(
            Translation3::new(self.position[0], self.position[1], self.position[2]),
            UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
        )
    }

    /// The pose as the simulator stores it: every component rounded to f32 and
    /// widened back, so a dictionary rebuilds bit-identical bodies.
    pub fn quantized(&self) -> Pose {
        Pose {
            position: self.position.map(|v| f64::from(v as f32)),
            quaternion: self.quaternion.map(|v| f64::from(v as f32)),
        }
    }

    /// Rotation about the world z axis, radians.
    pub fn yaw(&self) -> f64 {
        let iso = self.isometry();
        let x = iso.rotation * Vector3::x();
        x.y.atan2(x.x)
    }
}

/// Isometry for a position and a yaw about z.
pub fn at_yaw(position: Vector3<f64>, yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(position),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
    )
}

/// Entity and fixed-object name -> pose. Sorted, so it serialises identically.
pub type PoseDict = BTreeMap<String, Pose>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantizing_is_idempotent() {
        let p = Pose::from_isometry(&at_yaw(Vector3::new(0.4, -0.1, 0.02), 0.7));
        let once = p.quantized();
        assert_eq!(once, once.quantized());
        assert!((once.yaw() - 0.7).abs() < 1e-6);
    }
}
