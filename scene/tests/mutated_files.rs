//! The asset loaders on mutated files: a URDF naming meshes, OBJ (with its
//! MTL and texture), STL (binary and ASCII), COLLADA and PNG,
//! with bytes flipped, cut, repeated or replaced by hostile snippets (deep
//! nesting, huge counts, odd numbers, paths out of the folder). An error or a
//! usable mesh, never a panic, a hang or an unbounded allocation. (Job files
//! and URDF numbers have their own: `common/tests/job_errors.rs`,
//! `sim/tests/scene_errors.rs`.) Bounded: a fixed number of cases. What it
//! found: an MTL's `Kd nan` or `Kd 9` reached the renderer as a colour.

use std::collections::BTreeMap;
use std::path::Path;

use leap_scene::assets::source::LoadOptions;
use leap_scene::assets::{AssetSource, mesh, texture};
use proptest::prelude::*;

/// A 3x2 RGB PNG.
fn png() -> Vec<u8> {
    let mut out = Vec::new();
    let mut e = png::Encoder::new(&mut out, 3, 2);
    e.set_color(png::ColorType::Rgb);
    let mut w = e.write_header().expect("header");
    w.write_image_data(&(0..18).map(|i| i * 14).collect::<Vec<u8>>())
        .expect("data");
    drop(w);
    out
}

/// A tetrahedron in binary and ASCII STL.
fn stls() -> (Vec<u8>, Vec<u8>) {
    let tris = [
        [[0.0f32, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]],
        [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
        [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]],
        [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
    ];
    let mut binary = vec![0u8; 80];
    binary.extend_from_slice(&(tris.len() as u32).to_le_bytes());
    let mut ascii = String::from("solid t\n");
    for t in &tris {
        binary.extend_from_slice(&[0u8; 12]);
        ascii.push_str(" facet normal 0 0 0\n  outer loop\n");
        for v in t {
            v.iter()
                .for_each(|c| binary.extend_from_slice(&c.to_le_bytes()));
            ascii.push_str(&format!("   vertex {} {} {}\n", v[0], v[1], v[2]));
        }
        binary.extend_from_slice(&[0u8; 2]);
        ascii.push_str("  endloop\n endfacet\n");
    }
    ascii.push_str("endsolid t\n");
    (binary, ascii.into_bytes())
}

const DAE: &str = r##"<?xml version="1.0" encoding="utf-8"?>
<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1">
  <asset><unit name="centimeter" meter="0.01"/><up_axis>Z_UP</up_axis></asset>
  <library_geometries><geometry id="g"><mesh>
    <source id="p"><float_array id="pa" count="12">0 0 0 1 0 0 0 1 0 0 0 1</float_array>
      <technique_common><accessor source="#pa" count="4" stride="3">
        <param name="X" type="float"/><param name="Y" type="float"/><param name="Z" type="float"/>
      </accessor></technique_common></source>
    <vertices id="v"><input semantic="POSITION" source="#p"/></vertices>
    <triangles count="4"><input semantic="VERTEX" source="#v" offset="0"/><p>0 2 1 0 1 3 0 3 2 1 2 3</p></triangles>
  </mesh></geometry></library_geometries>
  <library_visual_scenes><visual_scene id="s"><node id="n"><instance_geometry url="#g"/></node></visual_scene></library_visual_scenes>
  <scene><instance_visual_scene url="#s"/></scene>
</COLLADA>"##;

const URDF: &str = r#"<?xml version="1.0"?>
<robot name="thing">
  <link name="base">
    <inertial><mass value="0.05"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
    <visual><origin xyz="0 0 0.01" rpy="0 0 0"/><geometry><mesh filename="textured.obj" scale="0.02 0.02 0.02"/></geometry>
      <material name="m"><color rgba="0.2 0.4 0.6 1"/></material></visual>
    <collision><geometry><mesh filename="b.stl" scale="0.02 0.02 0.02"/></geometry></collision>
    <collision><geometry><box size="0.01 0.02 0.03"/></geometry></collision>
  </link>
</robot>
"#;

const MTL: &str = "newmtl obj_0\nKd 0.8 0.2 0.1\nmap_Kd tex.png\n";

/// The files each case starts from: (name, bytes).
fn seeds() -> Vec<(String, Vec<u8>)> {
    let disk = std::fs::read(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/ravens/hanoi/disk0.obj"),
    )
    .expect("a shipped OBJ");
    // Texture coordinates, so that the MTL's map is sampled.
    let mut textured = String::from("mtllib obj.mtl\nusemtl obj_0\n");
    textured.push_str("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nvt 0 0\nvt 1 0\nvt 0 1\nvt 1 1\n");
    textured.push_str("f 1/1 3/3 2/2\nf 1/1 2/2 4/4\nf 1/1 4/4 3/3\nf 2/2 3/3 4/4\n");
    let (binary, ascii) = stls();
    vec![
        ("m/disk.obj".into(), disk),
        ("m/textured.obj".into(), textured.into_bytes()),
        ("m/obj.mtl".into(), MTL.as_bytes().to_vec()),
        ("m/tex.png".into(), png()),
        ("m/b.stl".into(), binary),
        ("m/a.stl".into(), ascii),
        ("m/t.dae".into(), DAE.as_bytes().to_vec()),
        ("m/thing.urdf".into(), URDF.as_bytes().to_vec()),
    ]
}

static DEEP: std::sync::LazyLock<String> =
    std::sync::LazyLock::new(|| format!("{}{}", "<node>".repeat(5_000), "</node>".repeat(5_000)));

const SNIPPETS: &[&str] = &[
    "\0",
    "\n",
    "nan",
    "inf",
    "-1",
    "1e39",
    "1e400",
    "4294967295",
    "99999999999999999999",
    "v 1e30 0 0\n",
    "f 1 2 99999999\n",
    "f -5 -6 -7\n",
    "f 1\n",
    "vt nan nan\n",
    "mtllib ../../../etc/passwd\n",
    "mtllib /dev/zero\n",
    "map_Kd ../../x.png\n",
    "map_Kd /dev/zero\n",
    "newmtl obj_0\nmap_Kd tex.png\n",
    "usemtl none\n",
    "solid x\n",
    "<?xml version=\"1.0\"?>",
    "<!DOCTYPE x [<!ENTITY a \"aaaa\">]>",
    "&a;",
    "<p>",
    "</p>",
    "<float_array count=\"4294967295\">",
    "stride=\"0\"",
    "meter=\"0\"",
    "\u{FEFF}",
    "é",
    "\u{ff}\u{ff}\u{ff}\u{ff}",
    "IHDR",
    "IDAT",
    "\u{7f}",
];

/// Mutates `bytes`: flip one, cut, repeat a range, or insert a snippet (or
/// 5,000 levels of nesting).
fn mutate(bytes: &[u8], kind: u8, at: usize, len: usize, snippet: &str) -> Vec<u8> {
    let n = bytes.len().max(1);
    let at = at % n;
    let end = (at + len).min(bytes.len());
    let mut out = bytes.to_vec();
    match kind % 6 {
        0 if !out.is_empty() => out[at] ^= 1 << (len % 8),
        1 => out.truncate(at),
        2 => {
            let range = out[at.min(out.len())..end].to_vec();
            for _ in 0..(len % 8) {
                out.splice(end..end, range.iter().copied());
            }
        }
        3 => {
            out.splice(at.min(out.len())..end, DEEP.bytes());
        }
        4 => {
            // Binary STL: the count field, the same byte in every file.
            if out.len() >= 84 {
                out[80..84].copy_from_slice(&(len as u32 * 977_777).to_le_bytes());
            }
        }
        _ => {
            out.splice(at.min(out.len())..end, snippet.bytes());
        }
    }
    out
}

/// Whatever a mesh load returns: an error, or a mesh whose numbers are usable.
fn check_mesh(files: &AssetSource, name: &str) -> Result<(), TestCaseError> {
    let options = LoadOptions::default();
    if let Ok(m) = mesh::load(files, name, [0.01; 3], &options) {
        prop_assert!(!m.triangles.is_empty());
        prop_assert!(m.triangles.len() as u64 <= options.max_triangles);
        prop_assert!(m.vertices.iter().flatten().all(|c| c.is_finite()));
        prop_assert!(
            m.triangles
                .iter()
                .flatten()
                .all(|&i| (i as usize) < m.vertices.len())
        );
        if let Some(colors) = &m.colors {
            prop_assert_eq!(colors.len(), m.triangles.len());
            prop_assert!(colors.iter().flatten().all(|c| (0.0..=1.0).contains(c)));
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2_000, ..ProptestConfig::default() })]

    #[test]
    fn mutated_meshes_textures_and_materials_never_panic(
        which in any::<usize>(),
        kind in any::<u8>(),
        at in any::<usize>(),
        len in 0usize..64,
        snippet in prop::sample::select(SNIPPETS.to_vec()),
    ) {
        let seeds = seeds();
        let (name, bytes) = &seeds[which % seeds.len()];
        let mutated = mutate(bytes, kind, at, len, snippet);
        let mut files: BTreeMap<String, Vec<u8>> = seeds.iter().cloned().collect();
        files.insert(name.clone(), mutated);
        let files = AssetSource::Memory(files);
        if name.ends_with(".png") {
            if let Ok(t) = texture::load(&files, name) {
                let c = t.sample([0.3, 0.7]);
                prop_assert!(c.iter().all(|v| (0.0..=1.0).contains(v)));
            }
            // And through the mesh that samples it.
            check_mesh(&files, "m/textured.obj")?;
        } else if name.ends_with(".mtl") {
            check_mesh(&files, "m/textured.obj")?;
            check_mesh(&files, "m/disk.obj")?;
        } else if name.ends_with(".urdf") {
            // Ok or Err; a panic fails the property.
            let _ = files.load(name, &LoadOptions::default());
        } else {
            check_mesh(&files, name)?;
            let _ = files.load("m/thing.urdf", &LoadOptions::default());
        }
    }
}

/// The seeds themselves load: the property tests mutations of working files.
#[test]
fn every_seed_loads() {
    let files = AssetSource::Memory(seeds().into_iter().collect());
    for name in [
        "m/disk.obj",
        "m/textured.obj",
        "m/b.stl",
        "m/a.stl",
        "m/t.dae",
    ] {
        let m = mesh::load(&files, name, [0.01; 3], &LoadOptions::default())
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(!m.triangles.is_empty(), "{name}");
    }
    let textured =
        mesh::load(&files, "m/textured.obj", [0.01; 3], &LoadOptions::default()).expect("textured");
    let colors = textured.colors.expect("coloured by its texture");
    assert!(
        colors.iter().any(|c| *c != colors[0]),
        "the texture is sampled: {colors:?}"
    );
    assert!(texture::load(&files, "m/tex.png").is_ok());
    let thing = files
        .load("m/thing.urdf", &LoadOptions::default())
        .unwrap_or_else(|e| panic!("the URDF: {e}"));
    assert!(!thing.links.is_empty());
}
