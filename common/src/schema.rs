//! The job file's JSON Schema (draft 2020-12), derived from the types the
//! loader deserializes ([`JobSpec`]): a TOML editor (taplo's `#:schema` line)
//! and a drafting client check the structure the loader checks (sections,
//! keys, types, required fields), from one source. What only the compiler
//! sees (names that resolve, expressions that parse, a reachable goal) stays
//! the loader's: the schema cannot say it.

use std::borrow::Cow;

use schemars::{JsonSchema, Schema, SchemaGenerator, json_schema};

use crate::job_file::JobSpec;

/// Where the committed copy lives (what a job file's `#:schema` line names).
pub const COMMITTED: &str = "docs/job-schema.json";

/// The job file's schema, as JSON.
pub fn job_schema() -> serde_json::Value {
    let mut schema = schemars::schema_for!(JobSpec).to_value();
    schema["title"] = "leap job file".into();
    schema["description"] = "A long-horizon tabletop task for leap (docs/job-format.md): \
        entities, positions, constraints, operations, and the scene, dataset, schedule and \
        training settings."
        .into();
    schema
}

/// The schema as `coordinator schema` prints it: pretty, with a final newline.
pub fn job_schema_text() -> String {
    let mut text = serde_json::to_string_pretty(&job_schema()).unwrap_or_default();
    text.push('\n');
    text
}

/// What an entity's or position's attribute may hold (`radius = 3`,
/// `impassable = true`, `colour = "red"`): a number, a boolean or a word,
/// as `task.rs` reads them.
pub struct AttrValue;

impl JsonSchema for AttrValue {
    fn schema_name() -> Cow<'static, str> {
        "AttrValue".into()
    }

    fn json_schema(_: &mut SchemaGenerator) -> Schema {
        json_schema!({
            "description": "An attribute readable in expressions: a number, a boolean or a word (compared with == and != only).",
            "type": ["number", "boolean", "string"]
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_committed_schema_is_the_generated_one() {
        let committed = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("..")
            .join(COMMITTED);
        let text = std::fs::read_to_string(&committed).unwrap_or_default();
        assert!(
            text == job_schema_text(),
            "{COMMITTED} is not what the loader's types give; regenerate it: \
             cargo run --bin coordinator -- schema --out {COMMITTED}"
        );
    }

    #[test]
    fn sections_keys_and_required_fields_come_from_the_loader() {
        let schema = job_schema();
        let required: Vec<&str> = schema["required"]
            .as_array()
            .expect("required")
            .iter()
            .filter_map(|v| v.as_str())
            .collect();
        // The loader's JobSpec: these have no default.
        for key in ["task", "entities", "positions", "initial", "operations"] {
            assert!(required.contains(&key), "{key} is required: {required:?}");
        }
        for key in ["goal", "scene", "dataset", "train", "schedule"] {
            assert!(!required.contains(&key), "{key} is optional");
            assert!(schema["properties"][key].is_object(), "{key} is described");
        }
        // deny_unknown_fields: a misspelt key is an error, as at load.
        assert_eq!(schema["additionalProperties"], false);
        let defs = &schema["$defs"];
        assert_eq!(defs["DatasetSpec"]["additionalProperties"], false);
        assert_eq!(
            defs["DatasetSpec"]["properties"]["demos_per_transition"]["default"],
            10
        );
        let kinds: Vec<&serde_json::Value> = defs["PositionKind"]["oneOf"]
            .as_array()
            .expect("one of the kinds")
            .iter()
            .map(|k| &k["const"])
            .collect();
        assert_eq!(kinds, ["set", "stack"]);
    }
}
