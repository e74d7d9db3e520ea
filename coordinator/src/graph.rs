//! An SMSL state machine as an SVG picture, the drawing of the paper's figures:
//! states are circles in layers by breadth-first distance from the initial state,
//! transitions are arrows coloured by how far their demos are.
//!
//! Pure string building with no dependencies, so the coordinator can write it
//! (`coordinator plan --svg`) or serve it without a renderer. The output depends
//! only on the machine and the statuses: no hash-map order, no clock.

use std::collections::BTreeMap;
use std::fmt::{self, Write as _};

use leap_common::smsl::Smsl;

use crate::hub::transitions::TransitionStatus;

/// Its stroke colour: grey, blue, green, red.
fn colour(status: TransitionStatus) -> &'static str {
    match status {
        TransitionStatus::Pending => "#9e9e9e",
        TransitionStatus::Running => "#1e88e5",
        TransitionStatus::Done => "#43a047",
        TransitionStatus::Failed => "#e53935",
    }
}

/// Most states drawn. Beyond a few hundred circles a layered drawing is no longer
/// readable and the file grows with every transition; the states nearest the
/// initial state are the ones a reader looks for first.
pub const MAX_DRAWN_STATES: usize = 400;

const RADIUS: f64 = 14.0;
/// Between the centres of neighbouring columns and rows.
const COLUMN_GAP: f64 = 90.0;
const ROW_GAP: f64 = 40.0;
/// A layer with more states wraps into several columns, so that one wide layer
/// does not make the picture thousands of pixels tall.
const MAX_ROWS: usize = 30;
/// Room around the drawing; at least the widest bow of an edge off its column.
const MARGIN: f64 = 48.0;
/// Between the baselines of the header lines (title, legend, what was left out).
const LINE: f64 = 22.0;
/// A rough width of one 12 px sans-serif character, to make the canvas wide
/// enough for the header lines.
const CHAR_WIDTH: f64 = 7.0;

/// `u32::MAX` in [`Layout::slot`]: the state is not drawn.
const NOT_DRAWN: u32 = u32::MAX;

/// The machine as SVG: one `<g class="state">` per drawn state (`state initial`
/// for the initial one) with a `<title>` of its full name, one `<path class="edge
/// STATUS">` per drawn transition with a `<title>` of its goal, and a legend
/// (`class="legend-item STATUS" data-count="N"`) counting every transition of the
/// machine, drawn or not.
///
/// `status(i)` gives the status of `smsl.transitions[i]` (for a planned machine
/// `i` is also the transition's id); it is called once per transition, in order.
/// At most [`MAX_DRAWN_STATES`] states are drawn (those nearest the initial state,
/// then unreachable ones, each by id) with the transitions among them; a
/// `<text class="not-drawn">` line then says how many were left out.
pub fn svg(smsl: &Smsl, status: &dyn Fn(usize) -> TransitionStatus) -> String {
    let layout = Layout::of(smsl);
    let mut out = String::with_capacity(
        1024 + 160 * layout.nodes.len() + 220 * smsl.transitions.len().min(8 * MAX_DRAWN_STATES),
    );
    // Writing into a String cannot fail.
    let _ = draw(smsl, status, &layout, &mut out);
    out
}

/// Where each drawn state goes.
struct Layout {
    /// Per drawn state, in drawing order: its index in `smsl.states` and its centre.
    nodes: Vec<(usize, f64, f64)>,
    /// Per state of the machine: its place in `nodes`, or [`NOT_DRAWN`].
    slot: Vec<u32>,
    /// Per layer: its label and the x of its first column.
    layers: Vec<(String, f64)>,
    /// The x after the last column and the y below the tallest one, both
    /// relative to the graph's top left corner.
    width: f64,
    height: f64,
}

impl Layout {
    fn of(smsl: &Smsl) -> Layout {
        let n = smsl.states.len();
        let layers = layers(smsl);
        let mut columns: Vec<&[usize]> = Vec::new();
        let mut labels = Vec::new();
        for (label, states) in &layers {
            labels.push((label.clone(), columns.len()));
            columns.extend(states.chunks(MAX_ROWS));
        }
        let rows = columns.iter().map(|c| c.len()).max().unwrap_or(0);
        let mut nodes = Vec::new();
        let mut slot = vec![NOT_DRAWN; n];
        for (c, column) in columns.iter().enumerate() {
            let x = RADIUS + c as f64 * COLUMN_GAP;
            // Short columns are centred on the tallest one, as in the paper's figures.
            let shift = (rows - column.len()) as f64 * ROW_GAP / 2.0;
            for (r, &s) in column.iter().enumerate() {
                slot[s] = nodes.len() as u32;
                nodes.push((s, x, RADIUS + shift + r as f64 * ROW_GAP));
            }
        }
        Layout {
            nodes,
            slot,
            layers: labels
                .into_iter()
                .map(|(label, c)| (label, RADIUS + c as f64 * COLUMN_GAP))
                .collect(),
            width: if columns.is_empty() {
                0.0
            } else {
                2.0 * RADIUS + (columns.len() - 1) as f64 * COLUMN_GAP
            },
            height: if rows == 0 {
                0.0
            } else {
                2.0 * RADIUS + (rows - 1) as f64 * ROW_GAP
            },
        }
    }
}

/// The drawn states in layers: one per breadth-first distance from the initial
/// state (`d = 0`, `d = 1`, ...), then one of unreachable states; each sorted by
/// id, [`MAX_DRAWN_STATES`] in all.
fn layers(smsl: &Smsl) -> Vec<(String, Vec<usize>)> {
    let n = smsl.states.len();
    // Successors in compressed rows: a Vec per state would cost 24 bytes per state
    // of a machine of millions.
    let valid =
        |t: &&leap_common::smsl::SmslTransition| (t.from.0 as usize) < n && (t.to.0 as usize) < n;
    let mut start = vec![0u32; n + 1];
    for t in smsl.transitions.iter().filter(valid) {
        start[t.from.0 as usize + 1] += 1;
    }
    for s in 0..n {
        start[s + 1] += start[s];
    }
    let mut fill = start.clone();
    let mut targets = vec![0u32; start[n] as usize];
    for t in smsl.transitions.iter().filter(valid) {
        let f = &mut fill[t.from.0 as usize];
        targets[*f as usize] = t.to.0;
        *f += 1;
    }

    let mut layers = Vec::new();
    let mut seen = vec![false; n];
    let mut taken = 0;
    let initial = smsl.initial_state.0 as usize;
    let mut frontier = if initial < n {
        seen[initial] = true;
        vec![initial]
    } else {
        Vec::new()
    };
    let mut distance = 0;
    // Whole layers, so the states taken are the nearest; stop once enough are in.
    while !frontier.is_empty() && taken < MAX_DRAWN_STATES {
        let mut next = Vec::new();
        for &s in &frontier {
            for &t in &targets[start[s] as usize..start[s + 1] as usize] {
                if !std::mem::replace(&mut seen[t as usize], true) {
                    next.push(t as usize);
                }
            }
        }
        frontier.sort_unstable();
        frontier.truncate(MAX_DRAWN_STATES - taken);
        taken += frontier.len();
        layers.push((
            format!("d = {distance}"),
            std::mem::replace(&mut frontier, next),
        ));
        distance += 1;
    }
    // The search ran to its end unless the cap was reached, so what it did not
    // see is unreachable.
    if taken < MAX_DRAWN_STATES {
        let unreachable: Vec<usize> = (0..n)
            .filter(|&s| !seen[s])
            .take(MAX_DRAWN_STATES - taken)
            .collect();
        if !unreachable.is_empty() {
            layers.push(("unreachable".to_string(), unreachable));
        }
    }
    layers
}

fn draw(
    smsl: &Smsl,
    status: &dyn Fn(usize) -> TransitionStatus,
    layout: &Layout,
    out: &mut String,
) -> fmt::Result {
    // The edges first: their counts go into the legend above them, and the
    // circles drawn after them cover their ends.
    let mut edges = String::new();
    let mut counts = [0usize; 4];
    let mut drawn_edges = 0usize;
    // Transitions between the same two states, so each bows out a little further.
    let mut parallel: BTreeMap<(u32, u32), u32> = BTreeMap::new();
    // Ids out of range (a hand-edited SMSL JSON) count as not drawn.
    let slot_of = |id: u32| layout.slot.get(id as usize).copied().unwrap_or(NOT_DRAWN);
    for (i, t) in smsl.transitions.iter().enumerate() {
        let s = status(i);
        counts[s as usize] += 1;
        let (a, b) = (slot_of(t.from.0), slot_of(t.to.0));
        if a == NOT_DRAWN || b == NOT_DRAWN {
            continue;
        }
        drawn_edges += 1;
        let k = parallel.entry((a, b)).or_insert(0);
        let (_, ax, ay) = layout.nodes[a as usize];
        let (_, bx, by) = layout.nodes[b as usize];
        write!(
            edges,
            "<path class=\"edge {}\" data-transition=\"{}\" d=\"",
            s.name(),
            t.id
        )?;
        edge_path(&mut edges, (ax, ay), (bx, by), *k)?;
        *k += 1;
        writeln!(
            edges,
            "\" stroke=\"{}\" marker-end=\"url(#leap-arrow-{})\"><title>{}</title></path>",
            colour(s),
            s.name(),
            Xml(&t.goal)
        )?;
    }

    let title = format!(
        "{}: {} states, {} transitions",
        smsl.task,
        smsl.states.len(),
        smsl.transitions.len()
    );
    let legend: Vec<String> = TransitionStatus::ALL
        .iter()
        .map(|&s| format!("{} {}", s.name(), counts[s as usize]))
        .collect();
    let hidden_states = smsl.states.len() - layout.nodes.len();
    let hidden_edges = smsl.transitions.len() - drawn_edges;
    let left_out = (hidden_states > 0 || hidden_edges > 0).then(|| {
        format!(
            "{hidden_states} of {} states and {hidden_edges} of {} transitions not drawn: {}",
            smsl.states.len(),
            smsl.transitions.len(),
            if hidden_states > 0 {
                format!(
                    "only the {} states nearest the initial state are shown",
                    layout.nodes.len()
                )
            } else {
                "they name states the machine does not have".to_string()
            }
        )
    });

    // Header lines, then a row of layer labels, then the graph.
    let mut y = MARGIN / 2.0 + 12.0;
    let title_y = y;
    let legend_y = y + LINE;
    y += 2.0 * LINE;
    let left_out_y = y;
    if left_out.is_some() {
        y += LINE;
    }
    let labels_y = y;
    let top = y + 12.0;
    // A legend item: a short line, a gap, its text, a gap to the next one.
    let item_width = |text: &str| 36.0 + text.chars().count() as f64 * CHAR_WIDTH + 20.0;
    let text_width = [
        title.chars().count() as f64 * CHAR_WIDTH * 15.0 / 12.0,
        legend.iter().map(|t| item_width(t)).sum(),
        left_out
            .as_ref()
            .map_or(0.0, |t| t.chars().count() as f64 * CHAR_WIDTH),
    ]
    .into_iter()
    .fold(0.0, f64::max);
    let width = (2.0 * MARGIN + layout.width.max(text_width)).ceil();
    let height = (top + layout.height + MARGIN).ceil();

    writeln!(
        out,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{width}\" height=\"{height}\" viewBox=\"0 0 {width} {height}\" font-family=\"sans-serif\" role=\"img\">"
    )?;
    writeln!(out, "<title>{}</title>", Xml(&title))?;
    writeln!(
        out,
        "<style>.edge:hover{{stroke-width:3}}.state:hover circle{{fill:#fff8e1}}</style>"
    )?;
    // One arrowhead per status: a marker cannot take the colour of its line in SVG 1.1.
    out.push_str("<defs>\n");
    for s in TransitionStatus::ALL {
        writeln!(
            out,
            "<marker id=\"leap-arrow-{}\" viewBox=\"0 0 10 10\" refX=\"10\" refY=\"5\" markerWidth=\"9\" markerHeight=\"9\" markerUnits=\"userSpaceOnUse\" orient=\"auto\"><path d=\"M0,0L10,5L0,10z\" fill=\"{}\"/></marker>",
            s.name(),
            colour(s)
        )?;
    }
    out.push_str("</defs>\n");
    writeln!(out, "<rect width=\"100%\" height=\"100%\" fill=\"#fff\"/>")?;
    writeln!(
        out,
        "<text class=\"heading\" x=\"{MARGIN}\" y=\"{title_y}\" font-size=\"15\" font-weight=\"bold\">{}</text>",
        Xml(&title)
    )?;

    writeln!(out, "<g class=\"legend\" font-size=\"12\">")?;
    let mut x = MARGIN;
    for (&s, text) in TransitionStatus::ALL.iter().zip(&legend) {
        writeln!(
            out,
            "<g class=\"legend-item {}\" data-count=\"{}\"><line x1=\"{x}\" y1=\"{ly}\" x2=\"{x2}\" y2=\"{ly}\" stroke=\"{}\" stroke-width=\"3\"/><text x=\"{tx}\" y=\"{legend_y}\">{text}</text></g>",
            s.name(),
            counts[s as usize],
            colour(s),
            ly = legend_y - 4.0,
            x2 = x + 28.0,
            tx = x + 36.0,
        )?;
        x += item_width(text);
    }
    out.push_str("</g>\n");
    if let Some(text) = &left_out {
        writeln!(
            out,
            "<text class=\"not-drawn\" x=\"{MARGIN}\" y=\"{left_out_y}\" font-size=\"12\" fill=\"#b71c1c\">{}</text>",
            Xml(text)
        )?;
    }

    writeln!(
        out,
        "<g class=\"layers\" font-size=\"11\" fill=\"#757575\" text-anchor=\"middle\">"
    )?;
    for (label, lx) in &layout.layers {
        writeln!(
            out,
            "<text x=\"{:.1}\" y=\"{labels_y}\">{}</text>",
            MARGIN + lx,
            Xml(label)
        )?;
    }
    out.push_str("</g>\n");

    // The graph, moved below the header.
    writeln!(
        out,
        "<g class=\"graph\" transform=\"translate({MARGIN} {top})\">"
    )?;
    writeln!(
        out,
        "<g class=\"graph-edges\" fill=\"none\" stroke-width=\"1.5\">"
    )?;
    out.push_str(&edges);
    out.push_str("</g>\n");
    writeln!(
        out,
        "<g class=\"graph-states\" font-size=\"11\" text-anchor=\"middle\">"
    )?;
    let initial = smsl.initial_state.0 as usize;
    for &(s, x, y) in &layout.nodes {
        let state = &smsl.states[s];
        let (class, outline) = if s == initial {
            ("state initial", 3.5)
        } else {
            ("state", 1.5)
        };
        let label = state.id.to_string();
        // Long ids (big machines) get a smaller font to stay inside the circle.
        let size = match label.len() {
            0..=2 => 11,
            3 => 9,
            _ => 7,
        };
        writeln!(
            out,
            "<g class=\"{class}\" data-state=\"{}\"><title>{}</title><circle cx=\"{x:.1}\" cy=\"{y:.1}\" r=\"{RADIUS}\" fill=\"#fff\" stroke=\"#333\" stroke-width=\"{outline}\"/><text x=\"{x:.1}\" y=\"{y:.1}\" dy=\"0.35em\" font-size=\"{size}\">{label}</text></g>",
            state.id,
            Xml(&state.name)
        )?;
    }
    out.push_str("</g>\n</g>\n</svg>\n");
    Ok(())
}

/// The `d` of an edge from the circle at `a` to the one at `b`: a quadratic curve
/// that bows to the left of its direction, so `a -> b` and `b -> a` do not
/// overlap, and an edge in one column clears the circles it passes; the `k`-th
/// parallel edge bows further. It ends on the circle's outline, where the
/// arrowhead's tip goes.
fn edge_path(out: &mut String, a: (f64, f64), b: (f64, f64), k: u32) -> fmt::Result {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let length = dx.hypot(dy);
    if length < 1e-6 {
        // A transition back to its own state: a small loop over the circle.
        let (x, y) = a;
        let lift = 30.0 + 10.0 * f64::from(k.min(4));
        let rim = y - (RADIUS * RADIUS - 36.0).sqrt();
        return write!(
            out,
            "M{:.1} {rim:.1}C{:.1} {:.1} {:.1} {:.1} {:.1} {rim:.1}",
            x - 6.0,
            x - 24.0,
            rim - lift,
            x + 24.0,
            rim - lift,
            x + 6.0
        );
    }
    // The curve's widest point is half the control point's offset.
    let bow = (0.15 * length).min(40.0) + 14.0 * f64::from(k.min(4));
    let control = (
        (a.0 + b.0) / 2.0 + dy / length * bow,
        (a.1 + b.1) / 2.0 - dx / length * bow,
    );
    let start = toward(a, control, RADIUS);
    let end = toward(b, control, RADIUS + 0.5);
    write!(
        out,
        "M{:.1} {:.1}Q{:.1} {:.1} {:.1} {:.1}",
        start.0, start.1, control.0, control.1, end.0, end.1
    )
}

/// The point `distance` from `from` in the direction of `to`.
fn toward(from: (f64, f64), to: (f64, f64), distance: f64) -> (f64, f64) {
    let (dx, dy) = (to.0 - from.0, to.1 - from.1);
    let length = dx.hypot(dy).max(1e-9);
    (
        from.0 + dx / length * distance,
        from.1 + dy / length * distance,
    )
}

/// Text escaped for XML content and attribute values. Characters XML 1.0 does
/// not allow at all (control characters) become U+FFFD, so that a strange state
/// name cannot make the whole file unreadable.
pub struct Xml<'a>(pub &'a str);

impl fmt::Display for Xml<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for c in self.0.chars() {
            match c {
                '&' => f.write_str("&amp;")?,
                '<' => f.write_str("&lt;")?,
                '>' => f.write_str("&gt;")?,
                '"' => f.write_str("&quot;")?,
                '\'' => f.write_str("&apos;")?,
                '\t' | '\n' | '\r' => f.write_char(c)?,
                c if c < ' ' || c == '\u{FFFE}' || c == '\u{FFFF}' => f.write_char('\u{FFFD}')?,
                c => f.write_char(c)?,
            }
        }
        Ok(())
    }
}

// The job text the planner tests and benchmark use for big Towers of Hanoi
// (`--set` cannot add rings: it edits values, not arrays of tables).
#[cfg(test)]
use leap_fixtures::hanoi;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::graph::hanoi;
    use leap_common::job_file::JobFile;
    use std::path::Path;

    fn plan_text(path: &Path, text: &str) -> Smsl {
        let job = JobFile::parse(path, text, &[]).expect("loads");
        leap_common::smsl::plan(&job.compile().expect("compiles")).expect("plans")
    }

    fn river() -> Smsl {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/river.toml");
        plan_text(&path, &std::fs::read_to_string(&path).expect("reads"))
    }

    /// Every tag is closed, in order, the root is one `<svg>`, and `&` only starts
    /// an entity: a tiny well-formedness check (escaping keeps `<` and `>` out of
    /// attribute values, so a tag ends at its first `>`).
    fn assert_well_formed(svg: &str) {
        assert_eq!(svg.matches("<svg").count(), 1);
        assert_eq!(svg.matches("</svg>").count(), 1);
        assert!(svg.starts_with("<svg ") && svg.trim_end().ends_with("</svg>"));
        let mut stack: Vec<&str> = Vec::new();
        let mut rest = svg;
        while let Some(open) = rest.find('<') {
            let after = &rest[open + 1..];
            let close = after.find('>').expect("every < has its >");
            let tag = &after[..close];
            assert!(!tag.contains('<'), "a < inside the tag <{tag}>");
            if let Some(name) = tag.strip_prefix('/') {
                assert_eq!(
                    stack.pop(),
                    Some(name),
                    "</{name}> closes the last open tag"
                );
            } else if !tag.ends_with('/') {
                stack.push(tag.split_whitespace().next().expect("a tag name"));
            }
            rest = &after[close + 1..];
        }
        assert!(stack.is_empty(), "unclosed tags: {stack:?}");
        for (i, _) in svg.match_indices('&') {
            assert!(
                ["&amp;", "&lt;", "&gt;", "&quot;", "&apos;"]
                    .iter()
                    .any(|e| svg[i..].starts_with(e)),
                "a bare & at byte {i}"
            );
        }
    }

    /// The values of every `NAME="..."` attribute, in order.
    fn numbers<T: std::str::FromStr>(svg: &str, name: &str) -> Vec<T>
    where
        T::Err: std::fmt::Debug,
    {
        let key = format!("{name}=\"");
        svg.match_indices(&key)
            .map(|(i, _)| {
                let value = &svg[i + key.len()..];
                value[..value.find('"').expect("closed")]
                    .parse()
                    .expect("a number")
            })
            .collect()
    }

    /// Breadth-first distances from the initial state (`None`: unreachable).
    fn distances(m: &Smsl) -> Vec<Option<usize>> {
        let mut d = vec![None; m.states.len()];
        d[m.initial_state.0 as usize] = Some(0);
        let mut queue = std::collections::VecDeque::from([m.initial_state.0 as usize]);
        while let Some(s) = queue.pop_front() {
            for t in m.transitions.iter().filter(|t| t.from.0 as usize == s) {
                if d[t.to.0 as usize].is_none() {
                    d[t.to.0 as usize] = d[s].map(|x| x + 1);
                    queue.push_back(t.to.0 as usize);
                }
            }
        }
        d
    }

    #[test]
    fn graph_draws_every_state_and_transition_of_river_once() {
        let m = river();
        assert_eq!((m.states.len(), m.transitions.len()), (40, 92));
        let out = svg(&m, &|_| TransitionStatus::Pending);
        assert_well_formed(&out);
        assert_eq!(out.matches("class=\"state").count(), 40);
        assert_eq!(out.matches("class=\"state initial\"").count(), 1);
        assert_eq!(out.matches("class=\"edge ").count(), 92);
        assert_eq!(out.matches("class=\"edge pending\"").count(), 92);
        let states: Vec<u64> = numbers(&out, "data-state");
        let mut sorted = states.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..40).collect::<Vec<u64>>(), "each state once");
        // A title per state, per transition, and the picture's own.
        assert_eq!(out.matches("<title>").count(), 40 + 92 + 1);
        assert!(out.contains(&format!("<title>{}</title>", m.states[0].name)));
        assert!(out.contains(&format!("<title>{}</title>", m.transitions[0].goal)));
        assert!(out.contains("marker-end=\"url(#leap-arrow-pending)\""));
        assert!(!out.contains("not-drawn"), "nothing is left out");
    }

    #[test]
    fn graph_legend_counts_each_status() {
        let m = river();
        let status = |t: usize| match t % 7 {
            0 => TransitionStatus::Done,
            1 | 2 => TransitionStatus::Failed,
            3 => TransitionStatus::Running,
            _ => TransitionStatus::Pending,
        };
        let out = svg(&m, &status);
        assert_well_formed(&out);
        for s in TransitionStatus::ALL {
            let expected = (0..m.transitions.len()).filter(|&t| status(t) == s).count();
            assert!(expected > 0);
            let class = s.name();
            assert!(
                out.contains(&format!(
                    "class=\"legend-item {class}\" data-count=\"{expected}\""
                )),
                "{class}"
            );
            assert!(
                out.contains(&format!(">{class} {expected}</text>")),
                "{class}"
            );
            assert_eq!(
                out.matches(&format!("class=\"edge {class}\"")).count(),
                expected,
                "{class}"
            );
            assert_eq!(
                out.matches(&format!("stroke=\"{}\" marker-end", colour(s)))
                    .count(),
                expected,
                "{class} edges are drawn in its colour"
            );
        }
        // Edges are drawn in transition order: the first is done, the second failed.
        let first = out.find("class=\"edge ").expect("an edge");
        assert!(out[first..].starts_with("class=\"edge done\" data-transition=\"0\""));
    }

    #[test]
    fn graph_layers_follow_the_distance_from_the_initial_state() {
        let mut m = river();
        // Cut every way into one state: it is drawn in a last column of its own.
        let lost = m.transitions.last().expect("a transition").to;
        m.transitions.retain(|t| t.to != lost);
        let d = distances(&m);
        assert_eq!(d[lost.0 as usize], None);
        let out = svg(&m, &|_| TransitionStatus::Pending);
        assert_well_formed(&out);
        assert!(out.contains(">unreachable</text>"));
        assert!(out.contains(">d = 0</text>"));
        let ids: Vec<u64> = numbers(&out, "data-state");
        let cx: Vec<f64> = numbers(&out, "cx");
        assert_eq!(ids.len(), cx.len());
        let depth = |s: u64| d[s as usize].unwrap_or(usize::MAX);
        for (a, xa) in ids.iter().zip(&cx) {
            for (b, xb) in ids.iter().zip(&cx) {
                if depth(*a) < depth(*b) {
                    assert!(xa < xb, "state {a} is left of state {b}");
                }
                if depth(*a) == depth(*b) {
                    assert_eq!(xa, xb, "states {a} and {b} share a column");
                }
            }
        }
        assert_eq!(
            ids[0],
            u64::from(m.initial_state.0),
            "the initial state first"
        );
        // Within a column, by id.
        for w in ids.windows(2) {
            if depth(w[0]) == depth(w[1]) {
                assert!(w[0] < w[1]);
            }
        }
    }

    #[test]
    fn graph_escapes_text_for_xml() {
        let mut m = river();
        let nasty = "a<b&c\"d'e>f\u{1}";
        m.task = nasty.into();
        m.states[3].name = nasty.into();
        m.transitions[5].goal = nasty.into();
        let out = svg(&m, &|_| TransitionStatus::Pending);
        assert_well_formed(&out);
        let escaped = "a&lt;b&amp;c&quot;d&apos;e&gt;f\u{FFFD}";
        // The picture's title, the heading, the state's and the transition's titles.
        assert_eq!(out.matches(escaped).count(), 4);
        assert!(!out.contains("a<b"));
        assert!(!out.contains('\u{1}'));
    }

    #[test]
    fn graph_caps_a_large_machine_at_the_nearest_states() {
        let m = plan_text(Path::new("hanoi6.toml"), &hanoi::hanoi_job(6));
        assert_eq!(m.states.len(), 729);
        let out = svg(&m, &|t| {
            if t % 2 == 0 {
                TransitionStatus::Done
            } else {
                TransitionStatus::Pending
            }
        });
        assert_well_formed(&out);
        assert_eq!(out.matches("class=\"state").count(), MAX_DRAWN_STATES);
        let drawn = out.matches("class=\"edge ").count();
        assert!(drawn > 0);
        let line = format!(
            ">{} of 729 states and {} of {} transitions not drawn: only the {MAX_DRAWN_STATES} states nearest the initial state are shown</text>",
            729 - MAX_DRAWN_STATES,
            m.transitions.len() - drawn,
            m.transitions.len()
        );
        assert!(out.contains(&line), "{line}");
        assert!(out.contains("class=\"not-drawn\""));
        // The legend counts every transition, drawn or not.
        let done = m.transitions.len().div_ceil(2);
        assert!(out.contains(&format!("class=\"legend-item done\" data-count=\"{done}\"")));
        // No drawn state is farther from the initial state than one left out.
        let d = distances(&m);
        let ids: Vec<u64> = numbers(&out, "data-state");
        let mut is_drawn = vec![false; m.states.len()];
        for &s in &ids {
            is_drawn[s as usize] = true;
        }
        let depth = |s: usize| d[s].unwrap_or(usize::MAX);
        let farthest_drawn = ids.iter().map(|&s| depth(s as usize)).max();
        let nearest_left_out = (0..m.states.len())
            .filter(|&s| !is_drawn[s])
            .map(depth)
            .min();
        assert!(farthest_drawn <= nearest_left_out);
        // Exactly the transitions among the drawn states.
        let among = m
            .transitions
            .iter()
            .filter(|t| is_drawn[t.from.0 as usize] && is_drawn[t.to.0 as usize])
            .count();
        assert_eq!(drawn, among);
    }

    #[test]
    fn graph_sizes_the_canvas_and_is_deterministic() {
        let m = river();
        let out = svg(&m, &|_| TransitionStatus::Running);
        assert_eq!(out, svg(&m, &|_| TransitionStatus::Running));
        let head = &out[..out.find('>').expect("a root tag")];
        let width: f64 = numbers(head, "width")[0];
        let height: f64 = numbers(head, "height")[0];
        assert!(width > 200.0 && height > 100.0, "{width} x {height}");
        assert!(head.contains(&format!("viewBox=\"0 0 {width} {height}\"")));
        // Circles are placed in the graph group, which is moved below the header.
        let shift = &out[out.find("translate(").expect("a graph group") + 10..];
        let shift: Vec<f64> = shift[..shift.find(')').expect("closed")]
            .split(' ')
            .map(|v| v.parse().expect("a number"))
            .collect();
        for x in numbers::<f64>(&out, "cx") {
            assert!(shift[0] + x + RADIUS < width);
        }
        for y in numbers::<f64>(&out, "cy") {
            assert!(shift[1] + y + RADIUS < height);
        }
    }

    #[test]
    fn graph_survives_odd_machines() {
        // A loop back to its own state and an id out of range (hand-edited JSON).
        let mut m = river();
        let mut back = m.transitions[0].clone();
        back.to = back.from;
        let mut lost = m.transitions[1].clone();
        lost.to = leap_common::ids::StateId(9999);
        m.transitions.extend([back, lost]);
        let out = svg(&m, &|_| TransitionStatus::Pending);
        assert_well_formed(&out);
        assert_eq!(out.matches("class=\"edge ").count(), 93);
        assert!(out.contains(
            ">0 of 40 states and 1 of 94 transitions not drawn: they name states the machine does not have<"
        ));
        // No initial state among the states: all of them are unreachable.
        m.initial_state = leap_common::ids::StateId(9999);
        let out = svg(&m, &|_| TransitionStatus::Pending);
        assert_well_formed(&out);
        assert_eq!(out.matches("class=\"state").count(), 40);
        assert!(!out.contains("class=\"state initial"));
        assert!(out.contains(">unreachable</text>") && !out.contains(">d = 0</text>"));
        // Nothing at all.
        m.states.clear();
        m.transitions.clear();
        let out = svg(&m, &|_| TransitionStatus::Pending);
        assert_well_formed(&out);
        assert_eq!(out.matches("class=\"state").count(), 0);
        assert_eq!(out.matches("data-count=\"0\"").count(), 4);
    }
}
