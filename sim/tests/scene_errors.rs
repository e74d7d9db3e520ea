//! A bad [scene] section is rejected with a message naming the file and the problem.

use std::path::Path;

use leap_common::job::JobFile;
use leap_sim::runner::Simulator;

fn error_of(replace: (&str, &str)) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/hanoi.toml");
    let text = std::fs::read_to_string(&path).expect("hanoi.toml");
    let mutated = text.replace(replace.0, replace.1);
    assert_ne!(mutated, text, "mutation {replace:?} did not apply");
    // Keep the real path so assets resolve relative to jobs/.
    let job = JobFile::parse(&path, &mutated, &[]).expect("parses");
    match Simulator::new(&job) {
        Ok(_) => panic!("accepted {replace:?}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn scene_mistakes_are_named() {
    let cases = [
        (
            ("on = \"red_stand\"", "on = \"purple_stand\""),
            "unknown fixed object `purple_stand`",
        ),
        (
            (
                "asset = \"hanoi/ring_gray.urdf\"",
                "asset = \"hanoi/ring_grey.urdf\"",
            ),
            "ring_grey.urdf: cannot read the asset",
        ),
        (
            ("[scene.entities.gray]", "[scene.entities.grey]"),
            "unknown entity `grey`",
        ),
        (
            (
                "slots = [[0.0, 0.0, 0.01]]\n\n[scene.positions.red]",
                "slots = []\n\n[scene.positions.red]",
            ),
            "needs exactly one slot",
        ),
    ];
    for (replace, fragment) in cases {
        let msg = error_of(replace);
        assert!(msg.contains(fragment), "{msg:?} lacks {fragment:?}");
        assert!(msg.contains("hanoi"), "{msg:?} names no file");
    }
}

#[test]
fn a_job_without_a_scene_is_refused_by_the_simulator() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/blocks.toml");
    let job = JobFile::load(&path, &[]).expect("loads");
    let msg = Simulator::new(&job)
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(msg.contains("has no [scene] section"), "{msg}");
}
