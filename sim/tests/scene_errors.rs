//! A bad [scene] section or URDF is rejected with a message naming the job
//! file's line (or the URDF and its link) and the problem; mutated scenes and
//! URDFs never panic.

use std::path::{Path, PathBuf};

use leap_common::job_file::JobFile;
use leap_sim::runner::Simulator;
use proptest::prelude::*;

fn jobs_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs")
}

fn text_of(job: &str) -> String {
    std::fs::read_to_string(jobs_dir().join(job)).expect("shipped job")
}

/// Loads and sets up `job` with `replace` applied; the error message.
fn error_of(job: &str, replace: (&str, &str)) -> String {
    let path = jobs_dir().join(job);
    let text = text_of(job);
    let mutated = text.replacen(replace.0, replace.1, 1);
    assert_ne!(mutated, text, "mutation {replace:?} did not apply");
    // Keep the real path so assets resolve relative to jobs/.
    let result = JobFile::parse(&path, &mutated, &[])
        .map_err(|e| e.to_string())
        .and_then(|job| Simulator::new(&job).map(|_| ()).map_err(|e| e.to_string()));
    match result {
        Ok(()) => panic!("accepted {replace:?}"),
        Err(e) => e,
    }
}

/// Asserts the message names `fragment` and the line holding `line_text` after the edit.
fn assert_located(job: &str, replace: (&str, &str), fragment: &str, line_text: &str) {
    let msg = error_of(job, replace);
    let mutated = text_of(job).replacen(replace.0, replace.1, 1);
    let line = mutated
        .lines()
        .position(|l| l.contains(line_text))
        .expect("line text")
        + 1;
    assert!(msg.contains(fragment), "{msg:?} lacks {fragment:?}");
    assert!(
        msg.contains(&format!("{job}:{line}:")),
        "{msg:?} does not name {job}:{line}"
    );
}

#[test]
fn scene_mistakes_are_named_and_located() {
    let hanoi = "hanoi.toml";
    assert_located(
        hanoi,
        ("on = \"red_stand\"", "on = \"purple_stand\""),
        "unknown fixed object `purple_stand`",
        "on = \"purple_stand\"",
    );
    assert_located(
        hanoi,
        (
            "asset = \"hanoi/ring_gray.urdf\"",
            "asset = \"hanoi/ring_grey.urdf\"",
        ),
        "ring_grey.urdf: cannot read the asset",
        "ring_grey.urdf",
    );
    assert_located(
        hanoi,
        ("[scene.entities.gray]", "[scene.entities.grey]"),
        "unknown entity or kind `grey`",
        "[scene.entities.grey]",
    );
    assert_located(
        hanoi,
        (
            "slots = [[0.0, 0.0, 0.01]]\n\n[scene.positions.red]",
            "slots = []\n\n[scene.positions.red]",
        ),
        "needs exactly one slot",
        "slots = []",
    );
}

#[test]
fn scene_numbers_are_checked_at_load() {
    let river = "river.toml";
    let cases: [((&str, &str), &str, &str); 10] = [
        (
            ("position_m = 0.06", "position_m = -0.06"),
            "tolerance.position_m is -0.06",
            "position_m = -0.06",
        ),
        (
            ("position_m = 0.06", "position_m = nan"),
            "tolerance.position_m is NaN",
            "position_m = nan",
        ),
        (
            ("yaw_deg = 15.0", "yaw_deg = 0.0"),
            "tolerance.yaw_deg is 0",
            "yaw_deg = 0.0",
        ),
        (
            (
                "[scene]\n",
                "[scene]\nspawn = { x = [0.6, 0.4], y = [-0.4, 0.4] }\n",
            ),
            "spawn.x is [0.6, 0.4]",
            "spawn =",
        ),
        (
            (
                "[scene]\n",
                "[scene]\nspawn = { x = [0.3, 0.7], y = [-0.9, 0.4] }\n",
            ),
            "inside the table, y -0.5 to 0.5 m",
            "spawn =",
        ),
        (
            ("footprint_m = 0.08", "footprint_m = 0.5"),
            "would stand off the spawn area",
            "footprint_m = 0.5",
        ),
        (
            ("footprint_m = 0.08", "footprint_m = -1.0"),
            "footprint_m of `boat` is -1",
            "footprint_m = -1.0",
        ),
        (
            (
                "slots = [[0.03, 0.0, 0.01], [-0.03, 0.0, 0.01]]",
                "slots = [[0.03, 0.0, inf], [-0.03, 0.0, 0.01]]",
            ),
            "slot 0 of position `boat` is [0.03, 0.0, inf]",
            "slots = [[0.03, 0.0, inf]",
        ),
        (
            (
                "slots = [[0.03, 0.0, 0.01], [-0.03, 0.0, 0.01]]",
                "slots = [[0.03, 0.0, 0.01]]",
            ),
            "position `boat` has 1 slots, but some states put 2 entities there",
            "slots = [[0.03, 0.0, 0.01]]",
        ),
        (
            ("name = \"boat\"\nasset", "name = \"red_land\"\nasset"),
            "fixed object `red_land` is declared twice",
            "name = \"red_land\"\nasset",
        ),
    ];
    for (replace, fragment, line_text) in cases {
        // Multi-line needles: locate by their first line.
        let first = line_text.lines().next().expect("a line");
        if line_text.contains('\n') {
            let msg = error_of(river, replace);
            assert!(msg.contains(fragment), "{msg:?} lacks {fragment:?}");
            continue;
        }
        assert_located(river, replace, fragment, first);
    }
}

#[test]
fn a_library_object_is_named_by_its_line() {
    assert_located(
        "river.toml",
        (
            "asset = \"river/red_land.urdf\"",
            "object = { kind = \"mat\", size_m = [0.15, 0.15, 0.01], colour = \"mauve\" }",
        ),
        "no colour `mauve` in the library",
        "colour = \"mauve\"",
    );
    assert_located(
        "river.toml",
        (
            "asset = \"river/red_land.urdf\"",
            "asset = \"river/red_land.urdf\"\nobject = { kind = \"mat\", size_m = [0.15, 0.15, 0.01] }",
        ),
        "gives both `asset` and `object`",
        "object = {",
    );
    let msg = error_of("river.toml", ("asset = \"river/red_land.urdf\"\n", ""));
    assert!(
        msg.contains("`red_land` needs `asset = \"FILE.urdf\"` or `object = {"),
        "{msg}"
    );
}

#[test]
fn a_capacity_needs_its_slots() {
    assert_located(
        "river.toml",
        (
            "name = \"boat\"\nkind = \"set\"",
            "name = \"boat\"\nkind = \"set\"\ncapacity = 3",
        ),
        "position `boat` holds up to 3 (its capacity) but has 2 slots",
        "slots = [[0.03, 0.0, 0.01], [-0.03, 0.0, 0.01]]",
    );
}

#[test]
fn a_symmetry_is_one_order_or_none() {
    assert_located(
        "chess.toml",
        ("symmetric = true", "symmetric = true\nsymmetry = 4"),
        "give `symmetric = true` (yaw never checked) or `symmetry = N`",
        "symmetry = 4",
    );
    for bad in ["0", "361"] {
        let line = format!("asset = \"chess/star.urdf\"\nsymmetry = {bad}");
        assert_located(
            "chess.toml",
            ("asset = \"chess/star.urdf\"", &line),
            "the rotational order is 1 (none) to 360",
            &format!("symmetry = {bad}"),
        );
    }
}

#[test]
fn bad_urdf_geometry_is_named() {
    for (urdf, fragment) in [
        ("<robot name=\"x\"></robot>", "declares no <link>"),
        (
            "<robot name=\"x\"><link name=\"base\"><collision><geometry><box size=\"-0.1 0.1 0.1\"/></geometry></collision></link></robot>",
            "link `base`: a box of size [-0.1, 0.1, 0.1]",
        ),
        (
            "<robot name=\"x\"><link name=\"base\"><inertial><mass value=\"NaN\"/><inertia ixx=\"0\" ixy=\"0\" ixz=\"0\" iyy=\"0\" iyz=\"0\" izz=\"0\"/></inertial></link></robot>",
            "mass is NaN",
        ),
        (
            "<robot name=\"x\"><link name=\"base\"><collision><geometry><sphere radius=\"inf\"/></geometry></collision></link></robot>",
            "a sphere of size [inf]",
        ),
    ] {
        let msg = leap_sim::assets::parse(urdf, "thing.urdf")
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(
            msg.starts_with("thing.urdf:") && msg.contains(fragment),
            "{msg:?} lacks {fragment:?}"
        );
    }
}

#[test]
fn a_job_without_a_scene_is_refused_by_the_simulator() {
    // Blocks without the scene it ships with.
    let path = jobs_dir().join("blocks.toml");
    let text = text_of("blocks.toml");
    let sceneless = &text[..text
        .find("\n# Scene, from the object library")
        .expect("a scene")];
    let job = JobFile::parse(&path, sceneless, &[]).expect("loads");
    let msg = Simulator::new(&job)
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(msg.contains("has no [scene] section"), "{msg}");
}

/// Replaces the `n`-th number (of those the text holds) with `value`.
fn replace_number(text: &str, n: usize, value: &str) -> String {
    let bytes = text.as_bytes();
    let mut spans = Vec::new();
    let mut i = 0;
    while i < bytes.len() {
        let starts = bytes[i].is_ascii_digit()
            && (i == 0 || !(bytes[i - 1].is_ascii_alphanumeric() || bytes[i - 1] == b'_'));
        if starts {
            let start = if i > 0 && bytes[i - 1] == b'-' {
                i - 1
            } else {
                i
            };
            let mut end = i;
            while end < bytes.len() && (bytes[end].is_ascii_digit() || bytes[end] == b'.') {
                end += 1;
            }
            spans.push((start, end));
            i = end;
        } else {
            i += 1;
        }
    }
    if spans.is_empty() {
        return text.to_string();
    }
    let (start, end) = spans[n % spans.len()];
    format!("{}{value}{}", &text[..start], &text[end..])
}

const ODD_NUMBERS: [&str; 12] = [
    "0", "-0.0", "-1", "1e300", "-1e300", "1e-300", "nan", "inf", "-inf", "0.5", "100", "3",
];

proptest! {
    #![proptest_config(ProptestConfig { cases: 120, ..ProptestConfig::default() })]

    /// Any number of the [scene] section replaced by an odd one: an error or a
    /// working simulator, never a panic (spawning and settling a scene included).
    #[test]
    fn mutated_scene_sections_never_panic(
        file in 0usize..3,
        n in any::<usize>(),
        value in prop::sample::select(ODD_NUMBERS.to_vec()),
    ) {
        let name = ["hanoi.toml", "river.toml", "chess.toml"][file];
        let text = text_of(name);
        let split = text.find("[scene]").expect("a scene");
        let (head, scene) = text.split_at(split);
        let mutated = format!("{head}{}", replace_number(scene, n, value));
        if let Ok(job) = JobFile::parse(&jobs_dir().join(name), &mutated, &[])
            && let Ok(sim) = Simulator::new(&job)
            && let Ok(dict) = sim.spawn(sim.machine.initial_state, 1)
        {
            let _ = sim.world(&dict).poses(&sim.model);
        }
    }

    /// Any number of a URDF replaced by an odd one: parsing never panics, and a
    /// body that parses has usable measures.
    #[test]
    fn mutated_urdfs_never_panic(
        asset in 0usize..16,
        n in any::<usize>(),
        value in prop::sample::select(ODD_NUMBERS.to_vec()),
    ) {
        let assets = leap_sim::assets::generate();
        let (path, text) = &assets[asset % assets.len()];
        let mutated = replace_number(text, n, value);
        if let Ok(a) = leap_sim::assets::parse(&mutated, path)
            && !a.links.is_empty()
        {
            let s = leap_sim::surface::Surface::of(a.body());
            prop_assert!(s.height().is_finite());
            let _ = s.grasp(a.body());
        }
    }
}
