//! Operation name and goal templates: literal text with `{entity}`, `{from}`,
//! `{to}`, (goals only) `{onto}` and attribute slots (`{entity.colour}`,
//! `{to.size}`), parsed once and filled in one pass, so a label that happens
//! to contain `{to}` stays text.

/// Whose attribute a slot reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Who {
    /// The moved entity.
    Entity,
    /// The position it leaves.
    From,
    /// The position it goes to.
    To,
}

/// One piece of a template.
#[derive(Clone, Debug, PartialEq, Eq)]
enum Piece {
    Text(String),
    Entity,
    From,
    To,
    /// What the entity lands on: the top entity at `to` in the source state,
    /// else `to` itself (a transition's goal only: it depends on the state).
    Onto,
    /// An attribute's value, as the job file writes it.
    Attr(Who, String),
}

/// A parsed template.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Template(Vec<Piece>);

impl Template {
    /// Parses `text`; the error says what is wrong and where (a character offset).
    pub fn parse(text: &str) -> Result<Template, String> {
        let mut pieces = Vec::new();
        let mut literal = String::new();
        let mut rest = text;
        while let Some(i) = rest.find(['{', '}']) {
            literal.push_str(&rest[..i]);
            if rest[i..].starts_with('}') {
                return Err(format!(
                    "a `}}` without its `{{` at character {}; placeholders are {{entity}}, {{from}}, {{to}} and {{onto}}",
                    text.len() - rest.len() + i + 1
                ));
            }
            let after = &rest[i + 1..];
            let Some(close) = after.find('}').filter(|&c| !after[..c].contains('{')) else {
                return Err(format!(
                    "an unclosed `{{` at character {}; placeholders are {{entity}}, {{from}}, {{to}} and {{onto}}",
                    text.len() - rest.len() + i + 1
                ));
            };
            let piece = match &after[..close] {
                "entity" => Piece::Entity,
                "from" => Piece::From,
                "to" => Piece::To,
                "onto" => Piece::Onto,
                other if other.contains('.') => {
                    let (who, attr) = other.split_once('.').expect("a dot");
                    let who = match who {
                        "entity" => Who::Entity,
                        "from" => Who::From,
                        "to" => Who::To,
                        _ => {
                            return Err(format!(
                                "unknown placeholder `{{{other}}}`: attributes are read as {{entity.NAME}}, {{from.NAME}} or {{to.NAME}}"
                            ));
                        }
                    };
                    Piece::Attr(who, attr.to_string())
                }
                other => {
                    return Err(format!(
                        "unknown placeholder `{{{other}}}`; use {{entity}}, {{from}}, {{to}} or {{onto}}"
                    ));
                }
            };
            if !literal.is_empty() {
                pieces.push(Piece::Text(std::mem::take(&mut literal)));
            }
            pieces.push(piece);
            rest = &after[close + 1..];
        }
        literal.push_str(rest);
        if !literal.is_empty() {
            pieces.push(Piece::Text(literal));
        }
        Ok(Template(pieces))
    }

    /// Whether `{from}` (or an attribute of it) appears.
    pub fn uses_from(&self) -> bool {
        self.0
            .iter()
            .any(|p| matches!(p, Piece::From | Piece::Attr(Who::From, _)))
    }

    /// The attributes its slots read.
    pub fn attributes(&self) -> impl Iterator<Item = (Who, &str)> {
        self.0.iter().filter_map(|p| match p {
            Piece::Attr(who, name) => Some((*who, name.as_str())),
            _ => None,
        })
    }

    /// Whether `{onto}` appears (it reads the state: goals only).
    pub fn uses_onto(&self) -> bool {
        self.0.contains(&Piece::Onto)
    }

    /// The text with every slot filled; `from` is `None` where the operation does
    /// not fix its source (then the slot must not appear, or stays empty).
    /// `{onto}` reads as `{to}`.
    pub fn fill(&self, entity: &str, from: Option<&str>, to: &str) -> String {
        self.fill_onto(entity, from, to, to)
    }

    /// [`Template::fill`] with what the entity lands on for `{onto}`.
    pub fn fill_onto(&self, entity: &str, from: Option<&str>, to: &str, onto: &str) -> String {
        self.fill_all(entity, from, to, onto, &|_, _| String::new())
    }

    /// Every slot filled: labels, `{onto}`, and each attribute slot by `attr`.
    pub fn fill_all(
        &self,
        entity: &str,
        from: Option<&str>,
        to: &str,
        onto: &str,
        attr: &dyn Fn(Who, &str) -> String,
    ) -> String {
        let mut out = String::new();
        for p in &self.0 {
            match p {
                Piece::Text(t) => out.push_str(t),
                Piece::Entity => out.push_str(entity),
                Piece::From => out.push_str(from.unwrap_or("")),
                Piece::To => out.push_str(to),
                Piece::Onto => out.push_str(onto),
                Piece::Attr(who, name) => out.push_str(&attr(*who, name)),
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fills_in_one_pass() {
        let t = Template::parse("move the {entity} from {from} to the {to}").expect("parses");
        assert!(t.uses_from());
        assert_eq!(
            t.fill("{to} ring", Some("{from}"), "red stand"),
            "move the {to} ring from {from} to the red stand"
        );
    }

    #[test]
    fn onto_is_what_the_entity_lands_on() {
        let t = Template::parse("put the {entity} on the {onto}").expect("parses");
        assert!(t.uses_onto() && !t.uses_from());
        assert_eq!(
            t.fill_onto("red block", None, "middle spot", "green block"),
            "put the red block on the green block"
        );
        assert_eq!(
            t.fill("red block", None, "middle spot"),
            "put the red block on the middle spot"
        );
    }

    #[test]
    fn attribute_slots_are_filled_by_their_owner() {
        let t = Template::parse("move_{entity.colour}_block_to_{to}").expect("parses");
        assert_eq!(
            t.attributes().collect::<Vec<_>>(),
            vec![(Who::Entity, "colour")]
        );
        let filled = t.fill_all("block_a", None, "left", "left", &|who, name| {
            format!("{who:?}:{name}")
        });
        assert_eq!(filled, "move_Entity:colour_block_to_left");
        assert!(Template::parse("{from.size}").expect("parses").uses_from());
        let e = Template::parse("{goal.x}").expect_err("not an owner");
        assert!(e.contains("{entity.NAME}, {from.NAME} or {to.NAME}"), "{e}");
    }

    #[test]
    fn rejects_unbalanced_and_unknown_braces() {
        for (text, want) in [
            ("move {entity", "unclosed `{` at character 6"),
            ("move entity}", "a `}` without its `{` at character 12"),
            ("go to {there}", "unknown placeholder `{there}`"),
        ] {
            let e = Template::parse(text).expect_err(text);
            assert!(e.contains(want), "{text}: {e}");
        }
        assert_eq!(
            Template::parse("plain")
                .expect("parses")
                .fill("a", None, "b"),
            "plain"
        );
    }
}
