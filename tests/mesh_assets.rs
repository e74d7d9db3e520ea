//! Mesh assets end to end: Ravens' Hanoi (OBJ disks whose colliders are convex
//! decompositions) builds the same bytes with one worker or three, with the
//! decomposition cache cold or warm, and across a SIGKILL and resume; and a job
//! whose URDF names an unusable mesh is refused before anything is written,
//! with the job file's line, the URDF's line and what to do.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Output, Stdio};

use crate::support::{assert_same_files, refused, repo, summary};

const SMALL: &[&str] = &[
    "--set",
    "dataset.demos_per_transition=1",
    "--set",
    "dataset.transitions_per_shard=20",
];

/// `coordinator submit jobs/hanoi-ravens.toml` with its own decomposition cache.
fn submit(out: &Path, cache: &Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_coordinator"))
        .args(["submit", "jobs/hanoi-ravens.toml", "--json", "--out"])
        .arg(out)
        .args(SMALL)
        .args(extra)
        .env("LEAP_CACHE_DIR", cache)
        .current_dir(repo())
        .output()
        .expect("coordinator runs")
}

fn cached_decompositions(cache: &Path) -> usize {
    std::fs::read_dir(cache.join("decompositions")).map_or(0, |d| d.count())
}

#[test]
fn ravens_hanoi_builds_the_same_bytes_whatever_the_workers_and_the_cache() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (cold, other) = (dir.path().join("cache"), dir.path().join("cache-2"));
    let one = dir.path().join("one");
    let first = summary(&submit(&one, &cold, &["--workers", "1"]));
    assert_eq!(first["demos"], 78, "every transition of Table I once");
    assert_eq!(first["failed"], 0);
    assert_eq!(
        cached_decompositions(&cold),
        3,
        "one decomposition per disk, kept for the next build"
    );
    // Three workers on the warm cache, and one on another cold cache.
    let three = dir.path().join("three");
    summary(&submit(&three, &cold, &["--workers", "3"]));
    assert_same_files(&one, &three);
    let fresh = dir.path().join("fresh");
    summary(&submit(&fresh, &other, &["--workers", "1"]));
    assert_same_files(&one, &fresh);
    assert_eq!(cached_decompositions(&cold), 3, "nothing recomputed");

    // SIGKILLed after its second progress line, then resumed.
    let killed = dir.path().join("killed");
    let mut child = Command::new(env!("CARGO_BIN_EXE_coordinator"))
        .args(["submit", "jobs/hanoi-ravens.toml", "--out"])
        .arg(&killed)
        .args(SMALL)
        .args(["--workers", "2"])
        .env("LEAP_CACHE_DIR", &cold)
        .current_dir(repo())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("coordinator starts");
    let stderr = child.stderr.take().expect("piped");
    let mut seen = 0;
    for line in BufReader::new(stderr).lines() {
        if line.expect("utf-8").starts_with("progress:") {
            seen += 1;
            if seen == 2 {
                child.kill().expect("kill");
                break;
            }
        }
    }
    child.wait().expect("reaped");
    summary(&submit(&killed, &cold, &["--workers", "2"]));
    assert_same_files(&one, &killed);
}

/// River on YCB objects (jobs/river-ycb.toml: given hull sets, a scan as its
/// capped hull, a decomposed scan, a frame off its body, meshes drawn
/// simplified), with the cameras' views: the same bytes from one worker or three.
#[test]
fn river_on_ycb_objects_builds_the_same_bytes_with_one_worker_or_three() {
    let dir = tempfile::tempdir().expect("temp dir");
    let cache = dir.path().join("cache");
    let build = |name: &str, workers: &str| {
        let out = dir.path().join(name);
        let result = Command::new(env!("CARGO_BIN_EXE_coordinator"))
            .args(["submit", "jobs/river-ycb.toml", "--json", "--out"])
            .arg(&out)
            .args(["--set", "dataset.demos_per_transition=1"])
            .args(["--set", "dataset.cameras=true", "--workers", workers])
            .env("LEAP_CACHE_DIR", &cache)
            .current_dir(repo())
            .output()
            .expect("coordinator runs");
        let s = summary(&result);
        assert_eq!(
            (s["demos"].as_u64(), s["failed"].as_u64()),
            (Some(92), Some(0))
        );
        out
    };
    let (one, three) = (build("one", "1"), build("three", "3"));
    assert_same_files(&one, &three);
}

/// A job of one mesh entity on a box stand, in a folder of its own.
fn mesh_job(dir: &Path, urdf: &str, files: &[(&str, &[u8])], scene_extra: &str) -> String {
    let assets = dir.join("assets");
    std::fs::create_dir_all(assets.join("ur5")).expect("mkdir");
    std::fs::create_dir_all(assets.join("objs")).expect("mkdir");
    std::fs::copy(
        repo().join("assets/ur5/ur5_suction.urdf"),
        assets.join("ur5/ur5_suction.urdf"),
    )
    .expect("arm");
    std::fs::copy(
        repo().join("assets/river/red_land.urdf"),
        assets.join("land.urdf"),
    )
    .expect("land");
    std::fs::write(assets.join("objs/thing.urdf"), urdf).expect("urdf");
    for (name, bytes) in files {
        std::fs::write(assets.join(name), bytes).expect("mesh");
    }
    let job = format!(
        r#"[task]
name = "meshes"
description = "Move one mesh object between two lands."

[[entities]]
name = "thing"
label = "thing"

[[positions]]
name = "a"
label = "left land"
kind = "stack"

[[positions]]
name = "b"
label = "right land"
kind = "stack"

[initial]
a = ["thing"]

[[operations]]
name = "move_{{entity}}_to_{{to}}"
goal = "move the {{entity}} to the {{to}}"

[scene]
assets = "assets"
tolerance = {{ position_m = 0.01, yaw_deg = 15.0 }}
{scene_extra}

[[scene.fixed]]
name = "left"
asset = "land.urdf"
footprint_m = 0.11

[[scene.fixed]]
name = "right"
asset = "land.urdf"
footprint_m = 0.11

[scene.entities.thing]
asset = "objs/thing.urdf"
symmetric = true

[scene.positions.a]
on = "left"
slots = [[0.0, 0.0, 0.01]]

[scene.positions.b]
on = "right"
slots = [[0.0, 0.0, 0.01]]
"#
    );
    let path = dir.join("meshes.toml");
    std::fs::write(&path, job).expect("job");
    path.to_str().expect("utf-8").to_string()
}

fn thing_urdf(mesh: &str) -> String {
    format!(
        "<robot name=\"thing\">\n  <link name=\"base\">\n    <inertial><mass value=\"0.05\"/><inertia ixx=\"0\" ixy=\"0\" ixz=\"0\" iyy=\"0\" iyz=\"0\" izz=\"0\"/></inertial>\n    <collision>\n      <geometry><mesh filename=\"{mesh}\" scale=\"0.001 0.001 0.001\"/></geometry>\n    </collision>\n  </link>\n</robot>\n"
    )
}

const CUBE: &[u8] = b"v -10 -10 0\nv 10 -10 0\nv 10 10 0\nv -10 10 0\nv -10 -10 20\nv 10 -10 20\nv 10 10 20\nv -10 10 20\nf 1 3 2\nf 1 4 3\nf 5 6 7\nf 5 7 8\nf 1 2 6\nf 1 6 5\nf 2 3 7\nf 2 7 6\nf 3 4 8\nf 3 8 7\nf 4 1 5\nf 4 5 8\n";

/// A mesh the URDF names, the files beside it, `[scene]` settings, and a
/// fragment of the refusal.
type Case<'a> = (&'a str, Vec<(&'a str, &'a [u8])>, &'a str, &'a str);

#[test]
fn unusable_meshes_are_refused_with_both_lines_and_nothing_is_written() {
    let nan = b"v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n";
    let huge = b"v 0 0 0\nv 1e9 0 0\nv 0 1 0\nf 1 2 3\n";
    let cases: Vec<Case> = vec![
        ("gone.obj", vec![], "", "not found"),
        (
            "thing.ply",
            vec![("objs/thing.ply", b"ply\n")],
            "",
            "unknown mesh format `.ply`",
        ),
        (
            "empty.obj",
            vec![("objs/empty.obj", b"v 0 0 0\n")],
            "",
            "no triangles",
        ),
        ("nan.obj", vec![("objs/nan.obj", nan)], "", "must be finite"),
        (
            "huge.obj",
            vec![("objs/huge.obj", huge)],
            "",
            "check the scale",
        ),
        (
            "../../outside.obj",
            vec![],
            "",
            "leads outside the assets folder",
        ),
        ("/etc/hostname", vec![], "", "is an absolute path"),
        (
            "package://nope/cube.obj",
            vec![],
            "",
            "names package `nope`",
        ),
        (
            "cube.obj",
            vec![("objs/cube.obj", CUBE)],
            "max_mesh_triangles = 4",
            "more than 4 triangles",
        ),
    ];
    for (mesh, files, extra, fragment) in cases {
        let dir = tempfile::tempdir().expect("temp dir");
        let job = mesh_job(dir.path(), &thing_urdf(mesh), &files, extra);
        let out = dir.path().join("out");
        let result = Command::new(env!("CARGO_BIN_EXE_coordinator"))
            .args(["submit", &job, "--workers", "1", "--out"])
            .arg(&out)
            .current_dir(repo())
            .output()
            .expect("coordinator runs");
        let stderr = refused(&result);
        assert!(stderr.contains(fragment), "{mesh}: {stderr}");
        assert!(
            stderr.contains("meshes.toml:") && stderr.contains("objs/thing.urdf:5"),
            "{mesh}: the job's line and the URDF's line: {stderr}"
        );
        assert!(!out.exists(), "{mesh}: nothing written");
    }
}

/// A convex mesh entity (a cube OBJ, its hull) is picked and placed, and a
/// `package://` path reaches it.
#[test]
fn a_convex_mesh_entity_builds_through_a_package_path() {
    let dir = tempfile::tempdir().expect("temp dir");
    let job = mesh_job(
        dir.path(),
        &thing_urdf("package://things/cube.obj"),
        &[("objs/cube.obj", CUBE)],
        "packages = { things = \"objs\" }",
    );
    let out = dir.path().join("out");
    let result = Command::new(env!("CARGO_BIN_EXE_coordinator"))
        .args(["submit", &job, "--json", "--workers", "1", "--out"])
        .arg(&out)
        .args(["--set", "dataset.demos_per_transition=3"])
        .env("LEAP_CACHE_DIR", dir.path().join("cache"))
        .current_dir(repo())
        .output()
        .expect("coordinator runs");
    let s = summary(&result);
    assert_eq!(s["demos"], 6);
    assert_eq!(s["failed"], 0, "the expert moves a hull-collider cube");
}

/// A mesh given as a set of convex hulls (a VHACD file) collides as those
/// hulls: it builds, and no decomposition is computed or cached.
#[test]
fn a_set_of_hulls_is_used_as_given() {
    let dir = tempfile::tempdir().expect("temp dir");
    // A 40 x 20 x 20 mm brick as two hulls with a 1 mm seam (millimetres).
    let obj = leap_fixtures::mesh::hulls_obj(&[
        ([-20.0, -10.0, 0.0], [0.0, 10.0, 20.0]),
        ([1.0, -10.0, 0.0], [20.0, 10.0, 20.0]),
    ]);
    let job = mesh_job(
        dir.path(),
        &thing_urdf("brick_hulls.obj"),
        &[("objs/brick_hulls.obj", obj.as_bytes())],
        "",
    );
    let cache = dir.path().join("cache");
    let result = Command::new(env!("CARGO_BIN_EXE_coordinator"))
        .args(["submit", &job, "--json", "--workers", "1", "--out"])
        .arg(dir.path().join("out"))
        .args(["--set", "dataset.demos_per_transition=3"])
        .env("LEAP_CACHE_DIR", &cache)
        .current_dir(repo())
        .output()
        .expect("coordinator runs");
    let s = summary(&result);
    assert_eq!(s["demos"], 6);
    assert_eq!(
        s["failed"], 0,
        "the expert moves a brick of two given hulls"
    );
    assert_eq!(
        cached_decompositions(&cache),
        0,
        "the hulls are used as given, not decomposed again"
    );
}

/// `submit` of `job` with one worker into a fresh folder under `dir`.
fn submit_into(job: &str, dir: &Path) -> Output {
    let out = tempfile::tempdir_in(dir).expect("temp dir");
    Command::new(env!("CARGO_BIN_EXE_coordinator"))
        .args(["submit", job, "--workers", "1", "--out"])
        .arg(out.path().join("out"))
        .current_dir(repo())
        .output()
        .expect("coordinator runs")
}

/// A one-triangle COLLADA file whose geometry sits `levels` nodes deep.
fn nested_dae(levels: usize) -> String {
    let mut dae = String::from(
        r##"<?xml version="1.0" encoding="utf-8"?>
<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1">
  <library_geometries><geometry id="g"><mesh>
    <source id="p"><float_array id="pa" count="9">0 0 0 1 0 0 0 1 0</float_array>
      <technique_common><accessor source="#pa" count="3" stride="3"><param name="X" type="float"/><param name="Y" type="float"/><param name="Z" type="float"/></accessor></technique_common></source>
    <vertices id="v"><input semantic="POSITION" source="#p"/></vertices>
    <triangles count="1"><input semantic="VERTEX" source="#v" offset="0"/><p>0 1 2</p></triangles>
  </mesh></geometry></library_geometries>
  <library_visual_scenes><visual_scene id="s">
"##,
    );
    dae.push_str(&"<node>".repeat(levels));
    dae.push_str("<instance_geometry url=\"#g\"/>");
    dae.push_str(&"</node>".repeat(levels));
    dae.push_str("\n  </visual_scene></library_visual_scenes>\n  <scene><instance_visual_scene url=\"#s\"/></scene>\n</COLLADA>\n");
    dae
}

#[test]
fn deeply_nested_xml_is_refused_at_its_line_before_any_parser_recurses() {
    // Thousands of levels overflowed the parsers' stacks and aborted `submit`
    // (and a service with its running builds): refused with the line instead.
    let dir = tempfile::tempdir().expect("temp dir");
    let mut deep = String::from("<robot name=\"thing\">\n  <link name=\"base\">\n");
    deep.push_str(&"<x>".repeat(10_000));
    deep.push_str(&"</x>".repeat(10_000));
    deep.push_str("\n  </link>\n</robot>\n");
    let job = mesh_job(&dir.path().join("urdf"), &deep, &[], "");
    let out = submit_into(&job, dir.path());
    let stderr = refused(&out);
    assert!(
        stderr.contains("objs/thing.urdf:3") && stderr.contains("nest more than 256 levels"),
        "{stderr}"
    );
    let dae = nested_dae(3_000);
    let job = mesh_job(
        &dir.path().join("dae"),
        &thing_urdf("thing.dae"),
        &[("objs/thing.dae", dae.as_bytes())],
        "",
    );
    let out = submit_into(&job, dir.path());
    let stderr = refused(&out);
    assert!(
        stderr.contains("thing.dae")
            && stderr.contains("line 10")
            && stderr.contains("nest more than"),
        "{stderr}"
    );
    // The same file a few levels deep is an ordinary mesh.
    let job = mesh_job(
        &dir.path().join("shallow"),
        &thing_urdf("thing.dae"),
        &[("objs/thing.dae", nested_dae(3).as_bytes())],
        "",
    );
    let out = submit_into(&job, dir.path());
    assert!(
        !String::from_utf8_lossy(&out.stderr).contains("nest more than"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
