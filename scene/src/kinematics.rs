//! UR5 kinematics from its published DH parameters: forward kinematics and the
//! closed-form inverse (Hawkins, "Analytic Inverse Kinematics for the Universal
//! Robots UR-5/UR-10 Arms", up to 8 solutions), choosing the one nearest the
//! current joints.

use nalgebra::{Isometry3, Matrix4, Translation3, UnitQuaternion, Vector3};
use std::f64::consts::{FRAC_PI_2, PI};

/// DH `d` offsets of the UR5 (CB series), metres.
pub const D: [f64; 6] = [0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823];
/// DH `a` lengths, metres.
pub const A: [f64; 6] = [0.0, -0.425, -0.39225, 0.0, 0.0, 0.0];
/// DH `alpha` twists, radians.
pub const ALPHA: [f64; 6] = [FRAC_PI_2, 0.0, 0.0, FRAC_PI_2, -FRAC_PI_2, 0.0];
/// Distance from the flange (tool0) to the suction tip along the tool z axis.
pub const SUCTION_LENGTH_M: f64 = 0.12;

/// Joint angles, radians.
pub type Joints = [f64; 6];

/// The fixed part of DH step `i`: `Tz(d) Tx(a) Rx(alpha)`.
pub fn dh_fixed(i: usize) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(A[i], 0.0, D[i]),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), ALPHA[i]),
    )
}

/// `A_i(theta) = Rz(theta) Tz(d) Tx(a) Rx(alpha)`.
fn dh(i: usize, theta: f64) -> Matrix4<f64> {
    let rz = Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), theta),
    );
    (rz * dh_fixed(i)).to_homogeneous()
}

/// Flange pose (tool0) in the arm's base frame.
pub fn forward(q: &Joints) -> Isometry3<f64> {
    let m = (0..6).fold(Matrix4::identity(), |m, i| m * dh(i, q[i]));
    to_isometry(&m)
}

/// Poses of the base and of every link frame 1..=6 (in the base frame), for drawing.
pub fn link_frames(q: &Joints) -> [Isometry3<f64>; 7] {
    let mut out = [Isometry3::identity(); 7];
    let mut m = Matrix4::identity();
    for i in 0..6 {
        m *= dh(i, q[i]);
        out[i + 1] = to_isometry(&m);
    }
    out
}

fn to_isometry(m: &Matrix4<f64>) -> Isometry3<f64> {
    let r = m.fixed_view::<3, 3>(0, 0).into_owned();
    let rot = nalgebra::Rotation3::from_matrix_unchecked(r);
    Isometry3::from_parts(
        Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
        UnitQuaternion::from_rotation_matrix(&rot),
    )
}

/// Every closed-form solution for a flange pose in the base frame (0 to 8).
pub fn inverse(target: &Isometry3<f64>) -> Vec<Joints> {
    struct All(Vec<Joints>);
    impl Visit for All {
        fn at_least(&self, _: &[(usize, f64)]) -> f64 {
            0.0
        }
        fn bound(&self) -> f64 {
            f64::INFINITY
        }
        fn solution(&mut self, q: Joints, _: usize) {
            self.0.push(q);
        }
    }
    let mut all = All(Vec::new());
    solve(target, &mut all);
    all.0
}

/// What [`solve`] reports to and asks.
trait Visit {
    /// The least distance of any solution with these joints fixed: branches
    /// are tried lowest first.
    fn at_least(&self, fixed: &[(usize, f64)]) -> f64;
    /// Branches whose least distance is above this are skipped.
    fn bound(&self) -> f64;
    /// A solution, with its position in [`inverse`]'s order.
    fn solution(&mut self, q: Joints, order: usize);

    /// Whether a branch with these joints fixed is worth solving.
    fn explore(&self, fixed: &[(usize, f64)]) -> bool {
        self.at_least(fixed) <= self.bound()
    }

    /// Two candidates for joint `j`, nearer first, each with its index in the
    /// unranked order.
    fn nearer_first(&self, j: usize, a: f64, b: f64) -> [(usize, f64); 2] {
        if self.at_least(&[(j, b)]) < self.at_least(&[(j, a)]) {
            [(1, b), (0, a)]
        } else {
            [(0, a), (1, b)]
        }
    }
}

/// The closed-form solutions, each branch (shoulder, wrist, elbow) tried in
/// the order of `visit`'s least distance for its first joint, and skipped
/// where that distance exceeds `visit`'s bound.
fn solve(target: &Isometry3<f64>, visit: &mut impl Visit) {
    let t = target.to_homogeneous();
    // theta1: the wrist centre p05 lies d6 behind the flange.
    let p05 = t * nalgebra::Vector4::new(0.0, 0.0, -D[5], 1.0);
    let r = p05.x.hypot(p05.y);
    if r < D[3] {
        return;
    }
    let psi = p05.y.atan2(p05.x);
    let phi = (D[3] / r).acos();
    // What depends on the target or on theta1 alone is computed once (the IK
    // runs once per physics step of every motion).
    let t60 = rigid_inverse(&t);
    for (i1, theta1) in visit.nearer_first(0, psi + phi + FRAC_PI_2, psi - phi + FRAC_PI_2) {
        if !visit.explore(&[(0, theta1)]) {
            continue;
        }
        let (s1, c1) = theta1.sin_cos();
        // theta5 from the flange position.
        let c5 = (t[(0, 3)] * s1 - t[(1, 3)] * c1 - D[3]) / D[5];
        if c5.abs() > 1.0 + 1e-9 {
            continue;
        }
        let i01 = rigid_inverse(&dh(0, theta1));
        let a5 = c5.clamp(-1.0, 1.0).acos();
        for (i5, theta5) in visit.nearer_first(4, a5, -a5) {
            let s5 = theta5.sin();
            // theta6 from the inverse transform's x and y axes.
            let theta6 = if s5.abs() < 1e-9 {
                0.0
            } else {
                let y = (-t60[(1, 0)] * s1 + t60[(1, 1)] * c1) / s5;
                let x = (t60[(0, 0)] * s1 - t60[(0, 1)] * c1) / s5;
                y.atan2(x)
            };
            if !visit.explore(&[(0, theta1), (4, theta5), (5, theta6)]) {
                continue;
            }
            // Reduce to the planar 3-link problem between frames 1 and 4.
            let t45 = dh(4, theta5);
            let t56 = dh(5, theta6);
            let i46 = rigid_inverse(&(t45 * t56));
            let t14 = i01 * t * i46;
            // Joints 2 and 3 turn about z1, so the planar problem lives in x1-y1.
            let (px, py) = (t14[(0, 3)], t14[(1, 3)]);
            let reach = px.hypot(py);
            let c3 = (reach * reach - A[1] * A[1] - A[2] * A[2]) / (2.0 * A[1] * A[2]);
            if c3.abs() > 1.0 + 1e-9 {
                continue;
            }
            let a3 = c3.clamp(-1.0, 1.0).acos();
            for (i3, theta3) in visit.nearer_first(2, a3, -a3) {
                let theta2 = py.atan2(px) - (A[2] * theta3.sin()).atan2(A[1] + A[2] * theta3.cos());
                if !visit.explore(&[
                    (0, theta1),
                    (4, theta5),
                    (5, theta6),
                    (1, theta2),
                    (2, theta3),
                ]) {
                    continue;
                }
                let t12 = dh(1, theta2);
                let t23 = dh(2, theta3);
                let i13 = rigid_inverse(&(t12 * t23));
                let t34 = i13 * t14;
                let theta4 = t34[(1, 0)].atan2(t34[(0, 0)]);
                visit.solution(
                    [theta1, theta2, theta3, theta4, theta5, theta6].map(wrap),
                    i1 * 4 + i5 * 2 + i3,
                );
            }
        }
    }
}

/// The inverse of a rigid transform (rotation and translation) as a matrix:
/// the rotation transposed, the translation turned back. A general 4x4
/// inverse per DH frame was a tenth of a demo's time.
fn rigid_inverse(m: &Matrix4<f64>) -> Matrix4<f64> {
    let r = m.fixed_view::<3, 3>(0, 0).transpose();
    let t = -(r * m.fixed_view::<3, 1>(0, 3));
    let mut out = Matrix4::identity();
    out.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    out.fixed_view_mut::<3, 1>(0, 3).copy_from(&t);
    out
}

/// Wraps an angle into (-pi, pi].
pub fn wrap(a: f64) -> f64 {
    let mut a = a % (2.0 * PI);
    if a > PI {
        a -= 2.0 * PI;
    } else if a <= -PI {
        a += 2.0 * PI;
    }
    a
}

/// The solution nearest `current` (each joint taken at its closest 2*pi turn), if any.
///
/// The same answer as the nearest of [`inverse`]'s solutions (the first of
/// those as near), found with less work: branches nearer `current` first, and
/// a branch skipped once the joints it fixes are already farther than the best
/// solution so far (the distance is the largest joint difference, so it can
/// only grow as joints are added). Runs once per physics step of every motion.
pub fn inverse_nearest(target: &Isometry3<f64>, current: &Joints) -> Option<Joints> {
    struct Nearest<'a> {
        current: &'a Joints,
        best: Option<(f64, usize, Joints)>,
    }
    impl Visit for Nearest<'_> {
        fn at_least(&self, fixed: &[(usize, f64)]) -> f64 {
            partial_distance(fixed, self.current)
        }
        fn bound(&self) -> f64 {
            self.best.map_or(f64::INFINITY, |(d, _, _)| d)
        }
        fn solution(&mut self, mut q: Joints, order: usize) {
            for (j, c) in q.iter_mut().zip(self.current) {
                *j = c + wrap(*j - c);
            }
            let d = distance(&q, self.current);
            if self
                .best
                .is_none_or(|(best, at, _)| (d, order) < (best, at))
            {
                self.best = Some((d, order, q));
            }
        }
    }
    let mut nearest = Nearest {
        current,
        best: None,
    };
    solve(target, &mut nearest);
    nearest.best.map(|(_, _, q)| q)
}

/// The largest difference of the joints fixed so far from `current`, computed
/// exactly as [`distance`] will compute it for the solution (wrapped, at its
/// closest turn), so that a skipped branch can never have been the nearest.
fn partial_distance(fixed: &[(usize, f64)], current: &Joints) -> f64 {
    fixed
        .iter()
        .map(|&(j, theta)| {
            let c = current[j];
            (c + wrap(wrap(theta) - c) - c).abs()
        })
        .fold(0.0, f64::max)
}

/// Largest absolute joint difference.
pub fn distance(a: &Joints, b: &Joints) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

// ---------------------------------------------------------------------------
// Frames of the arm on the table (base at the origin, yawed by pi, as in Ravens)

/// World pose of the arm base: at the origin, yawed by pi (as in Ravens).
pub fn world_from_base() -> Isometry3<f64> {
    crate::pose::at_yaw(Vector3::zeros(), PI)
}

/// A suction-tip pose pointing straight down at `position`, turned by `yaw`.
pub fn tip_pose(position: Vector3<f64>, yaw: f64) -> Isometry3<f64> {
    let down = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI);
    Isometry3::from_parts(Translation3::from(position), down)
}

/// The flange pose (in the base frame) that puts the tip at `tip` (world).
pub fn base_from_tip(tip: &Isometry3<f64>) -> Isometry3<f64> {
    world_from_base().inverse() * tip * Isometry3::translation(0.0, 0.0, -SUCTION_LENGTH_M)
}

/// World pose of the suction tip at joints `q`.
pub fn world_tip(q: &Joints) -> Isometry3<f64> {
    world_from_base() * forward(q) * Isometry3::translation(0.0, 0.0, SUCTION_LENGTH_M)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(state: &mut u64) -> f64 {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*state >> 11) as f64) / ((1u64 << 53) as f64)
    }

    #[test]
    fn inverse_round_trips_forward() {
        let mut s = 7u64;
        for _ in 0..500 {
            let q: Joints = std::array::from_fn(|_| (lcg(&mut s) * 2.0 - 1.0) * PI);
            let pose = forward(&q);
            let solutions = inverse(&pose);
            assert!(!solutions.is_empty(), "no solution for {q:?}");
            for sol in &solutions {
                let back = forward(sol);
                let dp = (back.translation.vector - pose.translation.vector).norm();
                let dr = back.rotation.angle_to(&pose.rotation);
                assert!(
                    dp < 1e-6 && dr < 1e-6,
                    "bad solution {sol:?} for {q:?}: {dp} {dr}"
                );
            }
            let nearest = inverse_nearest(&pose, &q).expect("solvable");
            assert!(
                distance(&nearest, &q) < 1e-5,
                "nearest {nearest:?} vs {q:?}"
            );
        }
    }

    /// The pruned search gives, bit for bit, the nearest of every solution.
    #[test]
    fn nearest_is_the_exhaustive_nearest() {
        let exhaustive = |pose: &Isometry3<f64>, current: &Joints| {
            inverse(pose)
                .into_iter()
                .map(|mut q| {
                    for (j, c) in q.iter_mut().zip(current) {
                        *j = c + wrap(*j - c);
                    }
                    q
                })
                .min_by(|a, b| distance(a, current).total_cmp(&distance(b, current)))
        };
        let mut s = 3u64;
        for i in 0..4000 {
            let q: Joints = std::array::from_fn(|_| (lcg(&mut s) * 2.0 - 1.0) * PI);
            let pose = forward(&q);
            // Near the pose's own joints (as in a motion), and anywhere.
            let current: Joints = if i % 2 == 0 {
                std::array::from_fn(|j| {
                    q[j] + (lcg(&mut s) - 0.5) * 0.2 + 2.0 * PI * (j % 2) as f64
                })
            } else {
                std::array::from_fn(|_| (lcg(&mut s) * 2.0 - 1.0) * 4.0)
            };
            let pruned = inverse_nearest(&pose, &current);
            let all = exhaustive(&pose, &current);
            assert_eq!(
                pruned.map(|q| q.map(f64::to_bits)),
                all.map(|q| q.map(f64::to_bits)),
                "pose of {q:?} from {current:?}"
            );
        }
    }

    #[test]
    fn rigid_inverse_matches_the_general_inverse() {
        let mut s = 11u64;
        for _ in 0..100 {
            let q: Joints = std::array::from_fn(|_| (lcg(&mut s) * 2.0 - 1.0) * PI);
            let m = forward(&q).to_homogeneous();
            let general = m.try_inverse().expect("invertible");
            assert!((rigid_inverse(&m) - general).abs().max() < 1e-12);
        }
    }

    #[test]
    fn unreachable_poses_have_no_solution() {
        let far = Isometry3::translation(2.0, 0.0, 0.0);
        assert!(inverse(&far).is_empty());
    }
}
