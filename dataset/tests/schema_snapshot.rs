//! The shard schema, snapshotted: a change to a column is a change to the dataset
//! format and shows up here as a reviewed diff (`LEAP_BLESS=1` rewrites the file).

use std::path::Path;

use leap_dataset::schema::schema;

fn describe(cameras: bool) -> String {
    let s = schema(cameras);
    let mut text = String::new();
    for f in s.fields() {
        text.push_str(&format!(
            "{}: {}{}\n",
            f.name(),
            f.data_type(),
            if f.is_nullable() { " (nullable)" } else { "" }
        ));
    }
    let hf: serde_json::Value =
        serde_json::from_str(&s.metadata()["huggingface"]).expect("JSON metadata");
    text.push_str(&format!(
        "huggingface: {}\n",
        serde_json::to_string_pretty(&hf).expect("JSON")
    ));
    text
}

#[test]
fn shard_schema_is_unchanged() {
    for (cameras, file) in [(false, "schema.snap"), (true, "schema_cameras.snap")] {
        let text = describe(cameras);
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/golden")
            .join(file);
        if std::env::var_os("LEAP_BLESS").is_some() {
            std::fs::write(&path, &text).expect("bless");
        }
        let expected =
            std::fs::read_to_string(&path).expect("snapshot (run with LEAP_BLESS=1 to create)");
        assert!(
            expected == text,
            "{file}: the dataset schema changed; review and re-bless with LEAP_BLESS=1"
        );
    }
}
