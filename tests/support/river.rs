//! A variant of jobs/river.toml the incremental-build tests share (the
//! coordinator's expansion test and the service's end-to-end test): its one
//! operation block split in two, onto the boat and off it, so that rewording
//! one block's goal leaves the other's shards alone.

/// The landing block's goal as it is first written.
pub const LANDING: &str = "move the {entity} from the boat to the {to}";

/// `river` (the text of jobs/river.toml) with two operation blocks; `landing`
/// words the second block's goal.
pub fn two_operation_blocks(river: &str, landing: &str) -> String {
    let start = river.find("[[operations]]").expect("operations");
    let end = start + river[start..].find("\n[dataset]").expect("dataset");
    let blocks = format!(
        r#"[[operations]]
name = "board_{{entity}}_from_{{from}}"
from = ["red_land", "green_land"]
to = ["boat"]
only = "adjacent(from, to)"
goal = "move the {{entity}} from the {{from}} onto the boat"

[[operations]]
name = "land_{{entity}}_on_{{to}}"
from = ["boat"]
to = ["red_land", "green_land"]
only = "adjacent(from, to)"
goal = "{landing}"
"#
    );
    format!("{}{blocks}{}", &river[..start], &river[end..])
}
