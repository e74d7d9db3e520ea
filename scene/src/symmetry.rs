//! An entity's rotational symmetry about the vertical axis: what yaw the
//! expert places it at and how its landing yaw is checked. A cube looks the
//! same turned 90 degrees (order 4), a rectangle turned 180 (order 2); a
//! ring at any turn (yaw never changed nor checked).

use std::f64::consts::PI;

use crate::kinematics::wrap;

/// How an entity's yaw matters.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Symmetry {
    /// Any yaw looks the same (`symmetric = true`): kept as picked, never checked.
    Any,
    /// The same every `360 / n` degrees (`symmetry = n`; 1: no symmetry).
    Order(u32),
}

impl Symmetry {
    /// From a job file's `symmetric` and `symmetry` (checked there: not both).
    pub fn of(symmetric: bool, symmetry: Option<u32>) -> Symmetry {
        match (symmetric, symmetry) {
            (true, _) => Symmetry::Any,
            (false, n) => Symmetry::Order(n.unwrap_or(1).max(1)),
        }
    }

    /// The yaw to place at: of the slot's yaw and its equivalent turns, the
    /// one nearest the entity's yaw now (the least turn for the arm). With
    /// no symmetry, the slot's yaw itself.
    pub fn target_yaw(self, slot_yaw: f64, entity_yaw: f64) -> f64 {
        match self {
            Symmetry::Any => entity_yaw,
            Symmetry::Order(1) => slot_yaw,
            Symmetry::Order(n) => {
                let period = 2.0 * PI / f64::from(n);
                let turns = (wrap(entity_yaw - slot_yaw) / period).round();
                wrap(slot_yaw + turns * period)
            }
        }
    }

    /// How far `yaw` is from `target` in degrees, up to the symmetry (at most
    /// 180 / n); `None` where yaw is not checked.
    pub fn yaw_error_deg(self, yaw: f64, target: f64) -> Option<f64> {
        let d = wrap(yaw - target);
        match self {
            Symmetry::Any => None,
            Symmetry::Order(1) => Some(d.abs().to_degrees()),
            Symmetry::Order(n) => {
                let period = 2.0 * PI / f64::from(n);
                Some((d - period * (d / period).round()).abs().to_degrees())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_symmetry_is_the_slot_yaw_bit_for_bit() {
        let s = Symmetry::Order(1);
        for (slot, now) in [(0.3, -2.0), (-1.1, 3.0), (2.9, 2.95)] {
            assert_eq!(s.target_yaw(slot, now).to_bits(), f64::to_bits(slot));
            assert_eq!(
                s.yaw_error_deg(now, slot),
                Some(wrap(now - slot).abs().to_degrees())
            );
        }
        assert_eq!(Symmetry::of(false, None), s);
    }

    #[test]
    fn a_cube_turns_at_most_45_degrees_and_is_checked_modulo_90() {
        let cube = Symmetry::Order(4);
        let slot = 0.2;
        for now in [-3.0, -1.0, 0.0, 1.4, 2.5, 3.1] {
            let target = cube.target_yaw(slot, now);
            assert!(
                wrap(target - now).abs() <= PI / 4.0 + 1e-12,
                "{now} -> {target}"
            );
            assert!(cube.yaw_error_deg(target, slot).expect("checked") < 1e-9);
        }
        // Landed 113 degrees from its slot: 23 degrees from the nearest quarter turn.
        let landed = slot + 113f64.to_radians();
        assert!((cube.yaw_error_deg(landed, slot).expect("checked") - 23.0).abs() < 1e-9);
        assert_eq!(
            Symmetry::Order(1)
                .yaw_error_deg(landed, slot)
                .map(f64::round),
            Some(113.0)
        );
        assert_eq!(Symmetry::of(true, None).yaw_error_deg(landed, slot), None);
        assert_eq!(Symmetry::Any.target_yaw(slot, 1.5), 1.5);
    }
}
