//! The object library: primitive objects a job file names by kind, size and
//! colour instead of writing a URDF (`object = { kind = "bowl", size_m =
//! [0.12, 0.12, 0.04], colour = "blue" }`). Each is generated as URDF text
//! (the generator that writes leap's own assets) and loaded like a file: its
//! frame at the centre of its bottom face, walls and floors as boxes.

use std::f64::consts::PI;

use leap_common::job_file::{Colour, ObjectKind, ObjectSpec};

use super::generate::{COLORS, object};
use super::{Rgb, Shape};

/// Walls and floors of trays and bowls, metres.
const WALL_M: f64 = 0.005;
/// Segments of a bowl's wall.
const BOWL_SEGMENTS: usize = 24;

/// The palette entry `name` names, or why none does (with the names).
fn palette(name: &str) -> Result<(&'static str, Rgb), String> {
    COLORS
        .iter()
        .find(|(c, _)| *c == name)
        .copied()
        .ok_or_else(|| {
            let names: Vec<&str> = COLORS.iter().map(|(c, _)| *c).collect();
            format!(
                "no colour `{name}` in the library; its colours: {}",
                names.join(", ")
            )
        })
}

/// The colour a job file's `colour` gives: a palette name, or RGB each within
/// 0 to 1.
pub fn colour(c: &Colour) -> Result<Rgb, String> {
    match c {
        Colour::Named(name) => palette(name).map(|(_, rgb)| rgb),
        Colour::Rgb(rgb) if rgb.iter().all(|v| (0.0..=1.0).contains(v)) => Ok(*rgb),
        Colour::Rgb(rgb) => Err(format!(
            "colour {rgb:?}: give red, green and blue each from 0 to 1, or a name"
        )),
    }
}

/// The URDF text of `spec` named `name`, or why it cannot be made (to be
/// said at the `object` key).
pub fn urdf(name: &str, spec: &ObjectSpec) -> Result<String, String> {
    let [x, y, z] = spec.size_m;
    if !spec
        .size_m
        .iter()
        .all(|s| s.is_finite() && *s > 0.0 && *s <= 1.0)
    {
        return Err(format!(
            "size_m {:?} must be three sizes above 0 and at most 1 m",
            spec.size_m
        ));
    }
    let colour_named = |name: &str| palette(name).map(|(c, _)| c);
    let colour = colour_named(&spec.colour)?;
    // Keys that belong to one kind are refused on the others, as typos.
    let only_for = |key: &str, set: bool, kind: ObjectKind| -> Result<(), String> {
        if set && spec.kind != kind {
            return Err(format!("`{key}` is for a {kind:?}, not a {:?}", spec.kind).to_lowercase());
        }
        Ok(())
    };
    only_for("squares", spec.squares.is_some(), ObjectKind::Board)?;
    only_for(
        "second_colour",
        spec.second_colour.is_some(),
        ObjectKind::Board,
    )?;
    only_for(
        "peg_radius_m",
        spec.peg_radius_m.is_some(),
        ObjectKind::PegStand,
    )?;
    let mass = spec.mass_kg.unwrap_or(0.1);
    if !(mass.is_finite() && mass > 0.0 && mass <= 10.0) {
        return Err(format!("mass_kg {mass} must be above 0 and at most 10"));
    }
    let round = |what: &str| {
        if (x - y).abs() > 1e-9 {
            return Err(format!(
                "a {what} is round: size_m gives its diameter twice, then its height ([{x}, {x}, {z}]), not [{x}, {y}, {z}]"
            ));
        }
        Ok(x / 2.0)
    };
    let thin_walls = |what: &str| {
        if x <= 2.0 * WALL_M || y <= 2.0 * WALL_M || z <= WALL_M {
            return Err(format!(
                "a {what} needs more than {} m a side and {WALL_M} m of height for its walls",
                2.0 * WALL_M
            ));
        }
        Ok(())
    };
    let at = |h: f64| [0.0, 0.0, h / 2.0];
    let parts = match spec.kind {
        ObjectKind::Block => vec![(at(z), [0.0; 3], Shape::Box([x, y, z]), colour)],
        ObjectKind::Mat => {
            if z > 0.01 {
                return Err(format!(
                    "a mat is at most 0.01 m thick, not {z}; use a block"
                ));
            }
            vec![(at(z), [0.0; 3], Shape::Box([x, y, z]), colour)]
        }
        ObjectKind::Cylinder => {
            let radius = round("cylinder")?;
            vec![(
                at(z),
                [0.0; 3],
                Shape::Cylinder { radius, length: z },
                colour,
            )]
        }
        ObjectKind::Tray => {
            thin_walls("tray")?;
            let wall = |xyz: [f64; 3], size: [f64; 3]| (xyz, [0.0; 3], Shape::Box(size), colour);
            vec![
                wall(at(WALL_M), [x, y, WALL_M]),
                wall([(x - WALL_M) / 2.0, 0.0, z / 2.0], [WALL_M, y, z]),
                wall([-(x - WALL_M) / 2.0, 0.0, z / 2.0], [WALL_M, y, z]),
                wall(
                    [0.0, (y - WALL_M) / 2.0, z / 2.0],
                    [x - 2.0 * WALL_M, WALL_M, z],
                ),
                wall(
                    [0.0, -(y - WALL_M) / 2.0, z / 2.0],
                    [x - 2.0 * WALL_M, WALL_M, z],
                ),
            ]
        }
        ObjectKind::Bowl => {
            let radius = round("bowl")?;
            thin_walls("bowl")?;
            let mid = radius - WALL_M / 2.0;
            let tangential = 2.0 * radius * (PI / BOWL_SEGMENTS as f64).tan();
            let mut parts = vec![(
                at(WALL_M),
                [0.0; 3],
                Shape::Cylinder {
                    radius,
                    length: WALL_M,
                },
                colour,
            )];
            parts.extend((0..BOWL_SEGMENTS).map(|k| {
                let a = 2.0 * PI * k as f64 / BOWL_SEGMENTS as f64;
                (
                    [mid * a.cos(), mid * a.sin(), z / 2.0],
                    [0.0, 0.0, a],
                    Shape::Box([WALL_M, tangential, z]),
                    colour,
                )
            }));
            parts
        }
        ObjectKind::Board => {
            let [rows, columns] = spec
                .squares
                .ok_or("a board needs `squares = [rows, columns]`")?;
            if !(1..=32).contains(&rows) || !(1..=32).contains(&columns) {
                return Err(format!(
                    "squares [{rows}, {columns}] must be 1 to 32 rows and columns"
                ));
            }
            if z > 0.01 {
                return Err(format!(
                    "a board is at most 0.01 m thick, not {z}; use blocks"
                ));
            }
            let second = colour_named(spec.second_colour.as_deref().unwrap_or("charcoal"))?;
            let (sx, sy) = (x / f64::from(rows), y / f64::from(columns));
            // Square (0, 0) is the board's +x, +y corner (row a, column 1).
            (0..rows)
                .flat_map(|r| (0..columns).map(move |c| (r, c)))
                .map(|(r, c)| {
                    let cx = x / 2.0 - sx * (f64::from(r) + 0.5);
                    let cy = y / 2.0 - sy * (f64::from(c) + 0.5);
                    let shade = if (r + c) % 2 == 0 { colour } else { second };
                    ([cx, cy, z / 2.0], [0.0; 3], Shape::Box([sx, sy, z]), shade)
                })
                .collect()
        }
        ObjectKind::PegStand => {
            const PLATE_M: f64 = 0.01;
            let radius = spec.peg_radius_m.unwrap_or(0.006);
            if !(radius.is_finite() && radius > 0.0 && 2.0 * radius < x.min(y)) {
                return Err(format!(
                    "peg_radius_m {radius} must be above 0 and leave the peg inside the plate ({x} x {y} m)"
                ));
            }
            if z <= PLATE_M {
                return Err(format!(
                    "a peg stand's height {z} must be above its plate's {PLATE_M} m"
                ));
            }
            vec![
                (at(PLATE_M), [0.0; 3], Shape::Box([x, y, PLATE_M]), colour),
                (
                    [0.0, 0.0, PLATE_M + (z - PLATE_M) / 2.0],
                    [0.0; 3],
                    Shape::Cylinder {
                        radius,
                        length: z - PLATE_M,
                    },
                    colour,
                ),
            ]
        }
    };
    Ok(object(name, mass, parts))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::assets::{AssetSource, LoadOptions, parse_with};

    fn spec(kind: ObjectKind, size_m: [f64; 3], colour: &str) -> ObjectSpec {
        ObjectSpec {
            kind,
            size_m,
            colour: colour.into(),
            mass_kg: None,
            squares: None,
            second_colour: None,
            peg_radius_m: None,
        }
    }

    #[test]
    fn every_kind_loads_with_its_size_and_colour() {
        let files = AssetSource::Memory(Default::default());
        for (kind, size) in [
            (ObjectKind::Block, [0.04, 0.04, 0.04]),
            (ObjectKind::Cylinder, [0.036, 0.036, 0.02]),
            (ObjectKind::Mat, [0.15, 0.15, 0.005]),
            (ObjectKind::Tray, [0.16, 0.12, 0.03]),
            (ObjectKind::Bowl, [0.12, 0.12, 0.04]),
            (ObjectKind::Board, [0.21, 0.21, 0.005]),
            (ObjectKind::PegStand, [0.1, 0.1, 0.08]),
        ] {
            let mut spec = spec(kind, size, "red");
            if kind == ObjectKind::Board {
                spec.squares = Some([3, 3]);
            }
            let text = urdf("thing", &spec).expect("made");
            let asset = parse_with(&text, "library/thing", &files, &LoadOptions::default())
                .unwrap_or_else(|e| panic!("{kind:?}: {e}"));
            let body = asset.body();
            assert!(!body.collisions.is_empty() && body.mass > 0.0, "{kind:?}");
            let top = crate::surface::Surface::of(body).height()
                + crate::surface::Surface::of(body).bottom;
            assert!(
                (top - size[2]).abs() < 1e-6,
                "{kind:?}: top at {top}, not {}",
                size[2]
            );
            assert!(text.contains("<material name=\"red\">"), "{kind:?}");
        }
    }

    #[test]
    fn bad_sizes_and_colours_say_what_to_do() {
        let err = |kind, size, colour| urdf("x", &spec(kind, size, colour)).unwrap_err();
        assert!(
            err(ObjectKind::Block, [0.04, 0.0, 0.04], "red").contains("above 0 and at most 1 m")
        );
        assert!(err(ObjectKind::Block, [0.04; 3], "mauve").contains("its colours: blue, red"));
        assert!(err(ObjectKind::Bowl, [0.1, 0.12, 0.04], "red").contains("diameter twice"));
        assert!(err(ObjectKind::Mat, [0.1, 0.1, 0.05], "red").contains("use a block"));
        assert!(err(ObjectKind::Tray, [0.008, 0.1, 0.03], "red").contains("for its walls"));
        assert!(err(ObjectKind::Board, [0.2, 0.2, 0.005], "red").contains("needs `squares"));
        assert!(err(ObjectKind::PegStand, [0.1, 0.1, 0.005], "red").contains("above its plate's"));
        let mut block = spec(ObjectKind::Block, [0.04; 3], "red");
        block.squares = Some([2, 2]);
        assert_eq!(
            urdf("x", &block).unwrap_err(),
            "`squares` is for a board, not a block"
        );
    }

    /// A board's squares alternate, (0, 0) at its +x, +y corner in `colour`;
    /// a peg stand is Hanoi's stand.
    #[test]
    fn boards_have_squares_and_stands_a_peg() {
        let mut board = spec(ObjectKind::Board, [0.3, 0.2, 0.005], "cream");
        board.squares = Some([3, 2]);
        board.second_colour = Some("steel".into());
        let text = urdf("board", &board).expect("made");
        assert_eq!(text.matches("<visual>").count(), 6, "{text}");
        let first = text.find("material name=\"cream\"/>").expect("cream");
        let corner = text
            .find("xyz=\"0.1 0.05 0.0025\"")
            .expect("the +x +y square");
        assert!(corner < first, "{text}");
        assert!(text.contains("material name=\"steel\"/>"));
        let stand = urdf(
            "stand",
            &spec(ObjectKind::PegStand, [0.1, 0.1, 0.08], "red"),
        )
        .expect("made");
        assert!(
            stand.contains("<cylinder radius=\"0.006\" length=\"0.07\"/>"),
            "{stand}"
        );
    }
}
