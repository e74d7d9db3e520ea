//! The compiled task: names resolved to indices, expressions type-checked,
//! operation templates expanded. Everything the planner needs, nothing it must parse.

use std::collections::BTreeMap;
use std::sync::Arc;

use crate::expr::{
    Attribute, Bindings, Env, Expr, ExprError, Scope, StateView, Ty, Value, Vocabulary,
};
use crate::job_file::{JobError, JobFile, PlanSpec, PositionKind};
use crate::template::Template;

/// Hard limit on entities and positions: states store indices as bytes.
pub const MAX_NAMES: usize = 254;

/// An entity or position with its goal-text label.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Named {
    /// Identifier.
    pub name: String,
    /// Words for language goals.
    pub label: String,
}

/// How a position orders its entities.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    /// Unordered.
    Set,
    /// Ordered, any order.
    Stack,
    /// Ordered by an entity attribute (index into `Vocabulary::entity_attrs`),
    /// largest at the bottom; ties keep declaration order.
    SortedStack(usize),
}

/// A position of the task.
#[derive(Clone, Debug)]
pub struct Position {
    /// Name and label.
    pub named: Named,
    /// Set or stack.
    pub layout: Layout,
}

/// The state a whole puzzle must reach, and where `[goal]` is written.
#[derive(Clone, Debug)]
pub struct Goal {
    /// Per position, entities bottom to top.
    pub stacks: Vec<Vec<u8>>,
    /// `path:line:column` of `[goal]`.
    pub location: String,
}

/// A named boolean constraint and where it was written.
#[derive(Clone, Debug)]
pub struct Constraint {
    /// Its key in the job file.
    pub name: String,
    /// The compiled expression.
    pub expr: Expr,
    /// `file:line:column`, for messages.
    pub location: String,
}

/// One concrete operation: move `entity` to `to` (from `from`, when fixed).
#[derive(Clone, Debug)]
pub struct Operation {
    /// Unique name, from the template.
    pub name: String,
    /// The moved entity.
    pub entity: u8,
    /// The required source position, if the template fixes one.
    pub from: Option<u8>,
    /// The destination.
    pub to: u8,
    /// Precondition on the source state.
    pub requires: Option<Arc<Constraint>>,
    /// Goal template, filled per transition with labels (the source position
    /// is known only then).
    pub goal: Template,
}

/// A kind of interchangeable pieces (`kind = "cross"` on its entities).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Kind {
    /// The kind's name and label (its name with `_` as spaces).
    pub named: Named,
    /// Its entities, in declaration order: the first stands for all in
    /// operations.
    pub members: Vec<u8>,
}

/// A task ready for planning.
#[derive(Clone, Debug)]
pub struct Task {
    /// `[task] name`.
    pub name: String,
    /// `[task] description`.
    pub description: String,
    /// Entities in declaration order.
    pub entities: Vec<Named>,
    /// Kinds of interchangeable pieces, in order of first declaration.
    pub kinds: Vec<Kind>,
    /// Per entity, the index of its kind in [`Task::kinds`], if any.
    pub kind_of: Vec<Option<u8>>,
    /// Positions in declaration order.
    pub positions: Vec<Position>,
    /// What expressions read.
    pub vocabulary: Vocabulary,
    /// The initial state: per position, entities bottom to top.
    pub initial: Vec<Vec<u8>>,
    /// The state a whole puzzle must reach (`[goal]`), if the job file names one.
    pub goal: Option<Goal>,
    /// Every state satisfies these.
    pub state_constraints: Vec<Constraint>,
    /// Every transition satisfies these.
    pub transition_constraints: Vec<Constraint>,
    /// All operations, template by template.
    pub operations: Vec<Operation>,
    /// Planner settings.
    pub plan: PlanSpec,
}

const STATE_SCOPE: Scope = Scope {
    reads_state: true,
    binds_operation: false,
};
const OPERATION_SCOPE: Scope = Scope {
    reads_state: true,
    binds_operation: true,
};
const STATIC_SCOPE: Scope = Scope {
    reads_state: false,
    binds_operation: true,
};

fn label_of(name: &str, label: &Option<String>) -> String {
    label.clone().unwrap_or_else(|| name.replace('_', " "))
}

impl Task {
    /// Compiles a loaded job file; see [`JobFile::compile`].
    pub fn compile(job: &JobFile) -> Result<Task, JobError> {
        let spec = &job.spec;
        let at = |span: std::ops::Range<usize>, msg: String| job.error_at(span.start, msg);
        let location = |span: std::ops::Range<usize>| -> String {
            match job.error_at(span.start, "") {
                JobError::Invalid {
                    path, line, column, ..
                } => format!("{path}:{line}:{column}"),
                // Written by an override: named by it, not as an error
                // with an empty message (it read "--set ...: ").
                JobError::Override { setting, .. } => format!("--set {setting}"),
                other => other.to_string(),
            }
        };

        if spec.entities.is_empty() || spec.positions.is_empty() {
            return Err(at(
                spec.task.name.span(),
                "the task has no states: declare at least one [[entities]] and one [[positions]]"
                    .into(),
            ));
        }
        if spec.entities.len() > MAX_NAMES || spec.positions.len() > MAX_NAMES {
            return Err(at(
                spec.task.name.span(),
                format!("at most {MAX_NAMES} entities and {MAX_NAMES} positions are supported"),
            ));
        }

        // Names: unique, identifier-shaped, not reserved.
        let mut seen: Vec<&str> = Vec::new();
        let all_names = spec
            .entities
            .iter()
            .map(|e| &e.name)
            .chain(spec.positions.iter().map(|p| &p.name));
        for name in all_names {
            let n = name.get_ref().as_str();
            if !is_name(n) {
                return Err(at(
                    name.span(),
                    format!(
                        "`{n}` is not a valid name: use ASCII letters (a-z, A-Z), digits and `_`, starting with a letter"
                    ),
                ));
            }
            if RESERVED.contains(&n) {
                return Err(at(
                    name.span(),
                    format!("`{n}` is reserved in expressions; pick another name"),
                ));
            }
            if seen.contains(&n) {
                return Err(at(
                    name.span(),
                    format!(
                        "`{n}` is declared twice (entity and position names share one namespace)"
                    ),
                ));
            }
            seen.push(n);
        }

        let entity_names: Vec<String> = spec
            .entities
            .iter()
            .map(|e| e.name.get_ref().clone())
            .collect();
        let position_names: Vec<String> = spec
            .positions
            .iter()
            .map(|p| p.name.get_ref().clone())
            .collect();
        let entity_index = |name: &toml::Spanned<String>| -> Result<u8, JobError> {
            entity_names
                .iter()
                .position(|n| n == name.get_ref())
                .map(|i| i as u8)
                .ok_or_else(|| {
                    at(
                        name.span(),
                        format!(
                            "unknown entity `{}`; entities: {}",
                            name.get_ref(),
                            entity_names.join(", ")
                        ),
                    )
                })
        };
        let position_index = |name: &toml::Spanned<String>| -> Result<u8, JobError> {
            position_names
                .iter()
                .position(|n| n == name.get_ref())
                .map(|i| i as u8)
                .ok_or_else(|| {
                    at(
                        name.span(),
                        format!(
                            "unknown position `{}`; positions: {}",
                            name.get_ref(),
                            position_names.join(", ")
                        ),
                    )
                })
        };

        let mut strings = Vec::new();
        let entity_attrs = attributes(
            job,
            spec.entities.iter().map(|e| (&e.name, &e.attrs)),
            &mut strings,
        )?;
        let position_attrs = attributes(
            job,
            spec.positions.iter().map(|p| (&p.name, &p.attrs)),
            &mut strings,
        )?;
        // Entities' and positions' attributes are two namespaces: a call's
        // argument says which one it reads (expr.rs).

        let (kinds, kind_of) = kinds_of(job, &entity_names, &position_names, &entity_attrs)?;

        let n = position_names.len();
        let mut adjacent = vec![false; n * n];
        for pair in &spec.adjacency.pairs {
            let (a, b) = pair.get_ref();
            let lookup = |name: &String| {
                position_names
                    .iter()
                    .position(|p| p == name)
                    .ok_or_else(|| {
                        at(
                            pair.span(),
                            format!(
                                "adjacency names unknown position `{name}`; positions: {}",
                                position_names.join(", ")
                            ),
                        )
                    })
            };
            let (a, b) = (lookup(a)?, lookup(b)?);
            adjacent[a * n + b] = true;
            if !spec.adjacency.directed {
                adjacent[b * n + a] = true;
            }
        }

        // A define's name must not hide another name, and its text must parse
        // (a typo in one no expression uses is still said, at its line).
        for (name, text) in &spec.define {
            let taken = entity_names.contains(name)
                || position_names.contains(name)
                || RESERVED.contains(&name.as_str())
                || entity_attrs
                    .iter()
                    .chain(&position_attrs)
                    .any(|a| &a.name == name);
            let plain = name
                .chars()
                .next()
                .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
                && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
            if taken || !plain {
                return Err(at(
                    text.span(),
                    format!(
                        "[define] `{name}`: a define needs a name of its own (letters, digits, `_`), not an entity, position, attribute, built-in or `entity`/`from`/`to`"
                    ),
                ));
            }
            crate::expr::check_size(text.get_ref())
                .and_then(|()| {
                    evalexpr::build_operator_tree::<evalexpr::DefaultNumericTypes>(text.get_ref())
                        .map(|_| ())
                        .map_err(|e| ExprError::Parse(e.to_string()))
                })
                .map_err(|e| at(text.span(), format!("[define] `{name}`: {e}")))?;
        }
        let vocabulary = Vocabulary {
            entities: entity_names.clone(),
            positions: position_names.clone(),
            adjacent,
            entity_attrs,
            position_attrs,
            defines: spec
                .define
                .iter()
                .map(|(name, text)| (name.clone(), text.get_ref().clone()))
                .collect(),
            strings,
            kinds: kind_of
                .iter()
                .map(|k| k.map(|k| kinds[usize::from(k)].named.name.clone()))
                .collect(),
        };

        let mut positions = Vec::with_capacity(n);
        for p in &spec.positions {
            let layout = match (p.kind, &p.order_by) {
                (PositionKind::Set, None) => Layout::Set,
                (PositionKind::Stack, None) => Layout::Stack,
                (PositionKind::Set, Some(by)) => {
                    return Err(at(by.span(), "`order_by` applies to stacks only".into()));
                }
                (PositionKind::Stack, Some(by)) => {
                    let i = vocabulary
                        .entity_attrs
                        .iter()
                        .position(|a| a.name == *by.get_ref())
                        .ok_or_else(|| {
                            at(
                                by.span(),
                                format!(
                                    "`order_by` names `{}`, which is not an entity attribute",
                                    by.get_ref()
                                ),
                            )
                        })?;
                    if !matches!(vocabulary.entity_attrs[i].ty, Ty::Int | Ty::Float) {
                        return Err(at(
                            by.span(),
                            format!(
                                "`order_by` needs a numeric attribute; `{}` is not",
                                by.get_ref()
                            ),
                        ));
                    }
                    // Ties would make two orders of one stack equally "sorted".
                    let values = &vocabulary.entity_attrs[i].values;
                    for a in 0..values.len() {
                        for b in a + 1..values.len() {
                            if values[a] == values[b] {
                                return Err(at(
                                    by.span(),
                                    format!(
                                        "`order_by = \"{}\"` needs a different value for every entity, but `{}` and `{}` both have {}; give them distinct values or use a free stack",
                                        by.get_ref(),
                                        entity_names[a],
                                        entity_names[b],
                                        plain(values[a])
                                    ),
                                ));
                            }
                        }
                    }
                    Layout::SortedStack(i)
                }
            };
            positions.push(Position {
                named: Named {
                    name: p.name.get_ref().clone(),
                    label: label_of(p.name.get_ref(), &p.label),
                },
                layout,
            });
        }

        // A placement ([initial], [goal]): every entity exactly once, stacks
        // consistent with their order.
        type PlacementSpec =
            toml::Spanned<std::collections::BTreeMap<String, Vec<toml::Spanned<String>>>>;
        let placement = |section: &str, spec: &PlacementSpec| -> Result<Vec<Vec<u8>>, JobError> {
            let mut stacks: Vec<Vec<u8>> = vec![Vec::new(); n];
            let mut placed = vec![false; entity_names.len()];
            let span = spec.span();
            for (position, entities) in spec.get_ref() {
                let p = position_names
                    .iter()
                    .position(|x| x == position)
                    .ok_or_else(|| {
                        at(
                            span.clone(),
                            format!(
                                "[{section}] names unknown position `{position}`; positions: {}",
                                position_names.join(", ")
                            ),
                        )
                    })?;
                for e in entities {
                    // A kind's name places the next of its members not yet placed.
                    let next_member =
                        kinds
                            .iter()
                            .find(|k| k.named.name == *e.get_ref())
                            .map(|k| {
                                k.members
                            .iter()
                            .copied()
                            .find(|&m| !placed[usize::from(m)])
                            .ok_or_else(|| {
                                at(
                                    e.span(),
                                    format!(
                                        "[{section}] places more `{}` pieces than the {} declared",
                                        e.get_ref(),
                                        k.members.len()
                                    ),
                                )
                            })
                            });
                    let i = match next_member {
                        Some(member) => member?,
                        None => entity_index(e)?,
                    };
                    if std::mem::replace(&mut placed[usize::from(i)], true) {
                        return Err(at(
                            e.span(),
                            format!("entity `{}` is placed twice in [{section}]", e.get_ref()),
                        ));
                    }
                    stacks[p].push(i);
                }
                if let Layout::SortedStack(attr) = positions[p].layout {
                    let mut sorted = stacks[p].clone();
                    sort_stack(&mut sorted, &vocabulary.entity_attrs[attr]);
                    if sorted != stacks[p] {
                        return Err(at(
                            span.clone(),
                            format!(
                                "[{section}] {position}: a stack ordered by `{}` lists entities bottom to top, largest first",
                                vocabulary.entity_attrs[attr].name
                            ),
                        ));
                    }
                }
            }
            if let Some(e) = placed.iter().position(|p| !p) {
                return Err(at(
                    span,
                    format!(
                        "[{section}] does not place entity `{}`; every entity needs a position",
                        entity_names[e]
                    ),
                ));
            }
            Ok(stacks)
        };
        let initial = placement("initial", &spec.initial)?;
        let goal = match &spec.goal {
            Some(g) => Some(Goal {
                stacks: placement("goal", g)?,
                location: location(g.span()),
            }),
            None => None,
        };

        let compile = |name: &str,
                       text: &toml::Spanned<String>,
                       scope: Scope|
         -> Result<Constraint, JobError> {
            let expr = Expr::compile(text.get_ref(), &vocabulary, scope, Ty::Bool)
                .map_err(|e: ExprError| at(text.span(), format!("{name}: {e}")))?;
            Ok(Constraint {
                name: name.to_string(),
                expr,
                location: location(text.span()),
            })
        };
        let mut state_constraints = spec
            .constraints
            .state
            .iter()
            .map(|(k, v)| compile(&format!("state constraint `{k}`"), v, STATE_SCOPE))
            .collect::<Result<Vec<_>, _>>()?;
        // A position's capacity is the constraint one would write by hand,
        // located at the capacity.
        for p in &spec.positions {
            let Some(capacity) = &p.capacity else {
                continue;
            };
            let name = p.name.get_ref();
            if *capacity.get_ref() == 0 {
                return Err(at(
                    capacity.span(),
                    format!(
                        "capacity 0 would keep `{name}` empty in every state; give 1 or more, or remove the position"
                    ),
                ));
            }
            let text = format!("count({name}) <= {}", capacity.get_ref());
            let expr = Expr::compile(&text, &vocabulary, STATE_SCOPE, Ty::Bool)
                .map_err(|e| at(capacity.span(), format!("capacity of `{name}`: {e}")))?;
            state_constraints.push(Constraint {
                name: format!("capacity of `{name}` ({text})"),
                expr,
                location: location(capacity.span()),
            });
        }
        // Per position, what it accepts, and a check of a placement against it.
        let accepts: Vec<Option<(Constraint, std::ops::Range<usize>)>> = spec
            .positions
            .iter()
            .map(|p| {
                p.accepts
                    .as_ref()
                    .map(|a| {
                        let name = format!("what `{}` accepts", p.name.get_ref());
                        compile(&name, a, STATIC_SCOPE).map(|c| (c, a.span()))
                    })
                    .transpose()
            })
            .collect::<Result<_, _>>()?;
        let takes = |entity: u8, position: u8| -> Result<bool, JobError> {
            let Some((c, span)) = &accepts[usize::from(position)] else {
                return Ok(true);
            };
            let env = Env {
                vocabulary: &vocabulary,
                state: None,
                bindings: Some(Bindings {
                    entity: u16::from(entity),
                    from: u16::from(position),
                    to: u16::from(position),
                }),
            };
            c.expr
                .holds(&env)
                .map_err(|e| at(span.clone(), format!("{}: {e}", c.name)))
        };
        for (section, stacks) in
            std::iter::once(("initial", &initial)).chain(goal.as_ref().map(|g| ("goal", &g.stacks)))
        {
            for (p, stack) in stacks.iter().enumerate() {
                for &e in stack {
                    if !takes(e, p as u8)? {
                        let span = accepts[p].as_ref().map(|(_, s)| s.clone()).unwrap_or(0..0);
                        return Err(at(
                            span,
                            format!(
                                "[{section}] puts `{}` on `{}`, which does not accept it",
                                entity_names[usize::from(e)],
                                position_names[p]
                            ),
                        ));
                    }
                }
            }
        }
        let transition_constraints = spec
            .constraints
            .transition
            .iter()
            .map(|(k, v)| compile(&format!("transition constraint `{k}`"), v, OPERATION_SCOPE))
            .collect::<Result<Vec<_>, _>>()?;

        let mut operations = Vec::new();
        for template in &spec.operations {
            let listed = match &template.entity {
                Some(list) => list
                    .iter()
                    .map(|e| {
                        // A kind's name stands for its members.
                        match kinds.iter().find(|k| k.named.name == *e.get_ref()) {
                            Some(k) => Ok(k.members[0]),
                            None => entity_index(e),
                        }
                    })
                    .collect::<Result<Vec<_>, _>>()?,
                None => (0..entity_names.len() as u8).collect(),
            };
            // One operation per kind: its first member stands for all.
            let mut entities: Vec<u8> = Vec::with_capacity(listed.len());
            for e in listed {
                let e = kind_of[usize::from(e)].map_or(e, |k| kinds[usize::from(k)].members[0]);
                if !entities.contains(&e) {
                    entities.push(e);
                }
            }
            if template.from.is_none()
                && let Some(k) = entities.iter().find_map(|&e| kind_of[usize::from(e)])
            {
                return Err(at(
                    template.name.span(),
                    format!(
                        "the operation moves `{}` pieces, which are interchangeable: give it a `from` list, so that where a piece is says which one moves",
                        kinds[usize::from(k)].named.name
                    ),
                ));
            }
            let froms: Vec<Option<u8>> = match &template.from {
                Some(list) => list
                    .iter()
                    .map(|p| position_index(p).map(Some))
                    .collect::<Result<Vec<_>, _>>()?,
                None => vec![None],
            };
            let tos = match &template.to {
                Some(list) => list
                    .iter()
                    .map(position_index)
                    .collect::<Result<Vec<_>, _>>()?,
                None => (0..n as u8).collect(),
            };
            let name_template = Template::parse(template.name.get_ref())
                .map_err(|e| at(template.name.span(), format!("operation name: {e}")))?;
            let goal_template = Template::parse(template.goal.get_ref())
                .map_err(|e| at(template.goal.span(), format!("goal: {e}")))?;
            // Attribute slots read attributes that exist on their owner's kind.
            for (t, span) in [
                (&name_template, template.name.span()),
                (&goal_template, template.goal.span()),
            ] {
                for (who, attr) in t.attributes() {
                    let (attrs, kind) = match who {
                        crate::template::Who::Entity => (&vocabulary.entity_attrs, "entities"),
                        _ => (&vocabulary.position_attrs, "positions"),
                    };
                    if !attrs.iter().any(|a| a.name == attr) {
                        let have: Vec<&str> = attrs.iter().map(|a| a.name.as_str()).collect();
                        return Err(at(
                            span.clone(),
                            format!(
                                "the template reads attribute `{attr}`, which {kind} do not have (theirs: {})",
                                if have.is_empty() {
                                    "none".to_string()
                                } else {
                                    have.join(", ")
                                }
                            ),
                        ));
                    }
                }
            }
            if name_template.uses_onto() {
                return Err(at(template.name.span(), "the name uses {onto}, which depends on the state; use it in `goal` (an operation's name is one for every state)".into()));
            }
            if template.from.is_none() && name_template.uses_from() {
                return Err(at(template.name.span(), "the name uses {from}, but the operation has no `from` list; without one, names would repeat".into()));
            }
            let only = template
                .only
                .as_ref()
                .map(|t| {
                    if template.from.is_none() && mentions_from(t.get_ref(), &vocabulary.defines) {
                        return Err(at(
                            t.span(),
                            "`only` reads `from`, but the operation has no `from` list".into(),
                        ));
                    }
                    compile("operation filter `only`", t, STATIC_SCOPE)
                })
                .transpose()?;
            let requires = template
                .requires
                .as_ref()
                .map(|t| {
                    compile(
                        &format!("operation `{}` requires", template.name.get_ref()),
                        t,
                        OPERATION_SCOPE,
                    )
                })
                .transpose()?
                .map(Arc::new);
            for &entity in &entities {
                for &from in &froms {
                    for &to in &tos {
                        if from == Some(to) {
                            continue;
                        }
                        // Never into a position that does not take it.
                        if !takes(entity, to)? {
                            continue;
                        }
                        if let Some(only) = &only {
                            let env = Env {
                                vocabulary: &vocabulary,
                                state: None,
                                bindings: Some(Bindings {
                                    entity: u16::from(entity),
                                    from: u16::from(from.unwrap_or(to)),
                                    to: u16::from(to),
                                }),
                            };
                            let keep = only
                                .expr
                                .holds(&env)
                                .map_err(|e| at(template.name.span(), format!("`only`: {e}")))?;
                            if !keep {
                                continue;
                            }
                        }
                        let to_name = &position_names[usize::from(to)];
                        let name = name_template.fill_all(
                            kind_of[usize::from(entity)]
                                .map_or(&entity_names[usize::from(entity)], |k| {
                                    &kinds[usize::from(k)].named.name
                                }),
                            from.map(|f| position_names[usize::from(f)].as_str()),
                            to_name,
                            to_name,
                            &|who, attr| {
                                vocabulary.attribute_text(who, attr, entity, from.unwrap_or(to), to)
                            },
                        );
                        if operations.iter().any(|o: &Operation| o.name == name) {
                            return Err(at(
                                template.name.span(),
                                format!(
                                    "operation name `{name}` comes out twice; add placeholders so names are unique"
                                ),
                            ));
                        }
                        operations.push(Operation {
                            name,
                            entity,
                            from,
                            to,
                            requires: requires.clone(),
                            goal: goal_template.clone(),
                        });
                    }
                }
            }
        }
        if operations.is_empty() {
            let span = spec
                .operations
                .first()
                .map_or(spec.task.name.span(), |o| o.name.span());
            return Err(at(span, "the task has no operations: add an [[operations]] template whose filter keeps some".into()));
        }

        let task = Task {
            name: spec.task.name.get_ref().clone(),
            description: spec.task.description.clone(),
            entities: spec
                .entities
                .iter()
                .map(|e| Named {
                    name: e.name.get_ref().clone(),
                    label: label_of(e.name.get_ref(), &e.label),
                })
                .collect(),
            kinds,
            kind_of,
            positions,
            vocabulary,
            initial,
            goal,
            state_constraints,
            transition_constraints,
            operations,
            plan: spec.plan.clone(),
        };
        let mut placements = vec![("initial", &task.initial, spec.initial.span())];
        if let (Some(goal), Some(written)) = (&task.goal, &spec.goal) {
            placements.push(("goal", &goal.stacks, written.span()));
        }
        for (section, stacks, span) in placements {
            let (position_of, level_of) = task.encode(stacks);
            if let Some(violated) = task
                .violated_state_constraint(&position_of, &level_of)
                .map_err(|(c, e)| {
                    at(
                        span.clone(),
                        format!("the {section} state: {} ({}): {e}", c.name, c.location),
                    )
                })?
            {
                return Err(at(
                    span,
                    format!(
                        "the {section} state violates {} ({}); fix [{section}] or the constraint",
                        violated.name, violated.location
                    ),
                ));
            }
        }
        Ok(task)
    }

    /// Dense per-entity arrays (position, level) of a placement.
    pub fn encode(&self, stacks: &[Vec<u8>]) -> (Vec<u8>, Vec<u8>) {
        let mut position_of = vec![0u8; self.entities.len()];
        let mut level_of = vec![0u8; self.entities.len()];
        for (p, stack) in stacks.iter().enumerate() {
            let ordered = self.positions[p].layout != Layout::Set;
            for (level, &e) in stack.iter().enumerate() {
                position_of[usize::from(e)] = p as u8;
                level_of[usize::from(e)] = if ordered { level as u8 } else { 0 };
            }
        }
        self.canonicalize(&mut position_of, &mut level_of);
        (position_of, level_of)
    }

    /// The entity that stands for `e` in operations and comparisons: the
    /// first member of its kind, or `e` itself.
    pub fn representative(&self, e: u8) -> u8 {
        self.kind_of[usize::from(e)].map_or(e, |k| self.kinds[usize::from(k)].members[0])
    }

    /// Whether `a` and `b` are the same entity or members of one kind.
    pub fn interchangeable(&self, a: u8, b: u8) -> bool {
        self.representative(a) == self.representative(b)
    }

    /// The name states and operations use for `e`: its kind's, if any.
    pub fn display_name(&self, e: u8) -> &str {
        match self.kind_of[usize::from(e)] {
            Some(k) => &self.kinds[usize::from(k)].named.name,
            None => &self.entities[usize::from(e)].name,
        }
    }

    /// The words language goals use for `e`: its kind's label, if any.
    pub fn display_label(&self, e: u8) -> &str {
        match self.kind_of[usize::from(e)] {
            Some(k) => &self.kinds[usize::from(k)].named.label,
            None => &self.entities[usize::from(e)].label,
        }
    }

    /// Gives the members of every kind their places in (position, level)
    /// order, so that states differing only in which member is where are one
    /// state (the multiset's representative).
    pub fn canonicalize(&self, position_of: &mut [u8], level_of: &mut [u8]) {
        for kind in &self.kinds {
            if kind.members.len() < 2 {
                continue;
            }
            let mut places: Vec<(u8, u8)> = kind
                .members
                .iter()
                .map(|&m| (position_of[usize::from(m)], level_of[usize::from(m)]))
                .collect();
            places.sort_unstable();
            for (&m, (p, l)) in kind.members.iter().zip(places) {
                position_of[usize::from(m)] = p;
                level_of[usize::from(m)] = l;
            }
        }
    }

    /// Whether the members of every kind are in (position, level) order.
    pub fn is_canonical(&self, position_of: &[u8], level_of: &[u8]) -> bool {
        self.kinds.iter().all(|kind| {
            kind.members.windows(2).all(|w| {
                let (a, b) = (usize::from(w[0]), usize::from(w[1]));
                (position_of[a], level_of[a]) <= (position_of[b], level_of[b])
            })
        })
    }

    /// The first state constraint the state violates, if any.
    pub fn violated_state_constraint(
        &self,
        position_of: &[u8],
        level_of: &[u8],
    ) -> Result<Option<&Constraint>, (&Constraint, crate::expr::EvalError)> {
        let mut scratch = Occupancy::new(self.positions.len());
        scratch.fill(position_of, level_of);
        for c in &self.state_constraints {
            if !c
                .expr
                .holds(&scratch.env(self, position_of, level_of, None))
                .map_err(|e| (c, e))?
            {
                return Ok(Some(c));
            }
        }
        Ok(None)
    }
}

/// Counts and tops per position, derived from the per-entity arrays; reused across states.
#[derive(Clone, Debug)]
pub struct Occupancy {
    /// Entities per position.
    pub count: Vec<u8>,
    /// Top entity per position ([`StateView::EMPTY`] if none).
    pub top: Vec<u8>,
}

impl Occupancy {
    /// Scratch space for `positions` positions.
    pub fn new(positions: usize) -> Occupancy {
        Occupancy {
            count: vec![0; positions],
            top: vec![StateView::EMPTY; positions],
        }
    }

    /// Recomputes counts and tops for one state.
    pub fn fill(&mut self, position_of: &[u8], level_of: &[u8]) {
        self.count.fill(0);
        self.top.fill(StateView::EMPTY);
        for (e, &p) in position_of.iter().enumerate() {
            let p = usize::from(p);
            self.count[p] += 1;
            let top = self.top[p];
            // In sets every level is 0: the last declared entity counts as "top".
            if top == StateView::EMPTY || level_of[e] >= level_of[usize::from(top)] {
                self.top[p] = e as u8;
            }
        }
    }

    /// The evaluation environment for this state.
    pub fn env<'a>(
        &'a self,
        task: &'a Task,
        position_of: &'a [u8],
        level_of: &'a [u8],
        bindings: Option<Bindings>,
    ) -> Env<'a> {
        Env {
            vocabulary: &task.vocabulary,
            state: Some(StateView {
                position_of,
                level_of,
                count: &self.count,
                top: &self.top,
            }),
            bindings,
        }
    }
}

/// A numeric attribute value as the job file writes it (`0.03`, `7`), for messages.
fn plain(value: Value) -> String {
    match value {
        Value::Int(i) => i.to_string(),
        Value::Float(f) => f.to_string(),
        Value::Bool(b) => b.to_string(),
        Value::Entity(i) | Value::Position(i) => i.to_string(),
        Value::Str(i) => format!("word {i}"),
    }
}

/// Sorts a stack by the attribute, largest at the bottom; stable for ties.
pub fn sort_stack(stack: &mut [u8], attr: &Attribute) {
    stack.sort_by(|&a, &b| {
        let key = |e: u8| match attr.values[usize::from(e)] {
            Value::Int(i) => i as f64,
            Value::Float(f) => f,
            _ => 0.0,
        };
        key(b).total_cmp(&key(a))
    });
}

/// The kinds of interchangeable pieces the entities declare, and each
/// entity's kind. A kind's name is one of its own (not an entity or position)
/// and its members share every attribute: what tells them apart would make
/// them not interchangeable.
#[allow(clippy::type_complexity)] // reason: the two tables are built together and used apart
fn kinds_of(
    job: &JobFile,
    entity_names: &[String],
    position_names: &[String],
    entity_attrs: &[Attribute],
) -> Result<(Vec<Kind>, Vec<Option<u8>>), JobError> {
    let mut kinds: Vec<Kind> = Vec::new();
    let mut kind_of = vec![None; entity_names.len()];
    for (e, spec) in job.spec.entities.iter().enumerate() {
        let Some(kind) = &spec.kind else { continue };
        let name = kind.get_ref();
        if !is_name(name)
            || entity_names.contains(name)
            || position_names.contains(name)
            || RESERVED.contains(&name.as_str())
        {
            return Err(job.error_at(
                kind.span().start,
                format!(
                    "kind `{name}` needs a name of its own (ASCII letters, digits and `_`, starting with a letter), not an entity's, a position's or a built-in's"
                ),
            ));
        }
        let k = match kinds.iter().position(|k| k.named.name == *name) {
            Some(k) => k,
            None => {
                kinds.push(Kind {
                    named: Named {
                        name: name.clone(),
                        label: name.replace('_', " "),
                    },
                    members: Vec::new(),
                });
                kinds.len() - 1
            }
        };
        let first = kinds[k].members.first().copied();
        if let Some(first) = first {
            for attr in entity_attrs {
                let (a, b) = (attr.values[usize::from(first)], attr.values[e]);
                if a != b {
                    return Err(job.error_at(
                        kind.span().start,
                        format!(
                            "`{}` and `{}` are both of kind `{name}` but differ in `{}`; members of a kind are interchangeable, so give them the same attributes or different kinds",
                            entity_names[usize::from(first)],
                            entity_names[e],
                            attr.name
                        ),
                    ));
                }
            }
        }
        kinds[k].members.push(e as u8);
        kind_of[e] = Some(k as u8);
    }
    Ok((kinds, kind_of))
}

/// Whether `n` is shaped as an entity's, position's or kind's name: ASCII
/// letters, digits and `_`, starting with a letter.
fn is_name(n: &str) -> bool {
    n.chars().next().is_some_and(|c| c.is_ascii_alphabetic())
        && n.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// Names the expression language keeps for itself.
const RESERVED: &[&str] = &[
    "entity", "from", "to", "true", "false", "at", "is_at", "count", "is_empty", "top", "bottom",
    "is_top", "height", "on", "adjacent", "abs", "min", "max",
];

/// Whether `text` reads `from`, itself or through the defines it uses.
fn mentions_from(text: &str, defines: &BTreeMap<String, String>) -> bool {
    fn reads(text: &str, defines: &BTreeMap<String, String>, seen: &mut Vec<String>) -> bool {
        if crate::expr::check_size(text).is_err() {
            return false; // compiling it reports the size
        }
        let Ok(tree) = evalexpr::build_operator_tree::<evalexpr::DefaultNumericTypes>(text) else {
            return false;
        };
        tree.iter_variable_identifiers().any(|v| {
            v == "from"
                || (!seen.iter().any(|s| s == v)
                    && defines.get(v).is_some_and(|d| {
                        seen.push(v.to_string());
                        reads(d, defines, seen)
                    }))
        })
    }
    reads(text, defines, &mut Vec::new())
}

/// Collects typed attributes; every owner must give every attribute, all of one type.
fn attributes<'a>(
    job: &JobFile,
    owners: impl Iterator<
        Item = (
            &'a toml::Spanned<String>,
            &'a std::collections::BTreeMap<String, toml::Spanned<toml::Value>>,
        ),
    > + Clone,
    strings: &mut Vec<String>,
) -> Result<Vec<Attribute>, JobError> {
    let mut names: Vec<String> = Vec::new();
    for (_, attrs) in owners.clone() {
        for k in attrs.keys() {
            if !names.contains(k) {
                names.push(k.clone());
            }
        }
    }
    names.sort();
    let mut out = Vec::new();
    for name in names {
        if RESERVED.contains(&name.as_str()) {
            let (owner, _) = owners.clone().next().expect("an owner declared it");
            return Err(job.error_at(
                owner.span().start,
                format!("attribute name `{name}` is reserved; pick another"),
            ));
        }
        let mut ty = None;
        let mut values = Vec::new();
        for (owner, attrs) in owners.clone() {
            let Some(v) = attrs.get(&name) else {
                return Err(job.error_at(owner.span().start, format!(
                    "`{}` lacks attribute `{name}`, which others of its kind have; give it a value",
                    owner.get_ref()
                )));
            };
            let (t, value) = match v.get_ref() {
                toml::Value::Integer(i) => (Ty::Int, Value::Int(*i)),
                toml::Value::Float(f) => (Ty::Float, Value::Float(*f)),
                toml::Value::Boolean(b) => (Ty::Bool, Value::Bool(*b)),
                toml::Value::String(word) => {
                    let i = strings.iter().position(|w| w == word).unwrap_or_else(|| {
                        strings.push(word.clone());
                        strings.len() - 1
                    });
                    (Ty::Str, Value::Str(i as u32))
                }
                _ => {
                    return Err(job.error_at(
                        v.span().start,
                        format!(
                            "attribute `{name}` must be a number, a boolean or a word (\"red\")"
                        ),
                    ));
                }
            };
            // Mixed ints and floats are all floats.
            let t = match (ty, t) {
                (None, t) => t,
                (Some(a), b) if a == b => a,
                (Some(Ty::Int | Ty::Float), Ty::Int | Ty::Float) => Ty::Float,
                (Some(a), b) => {
                    return Err(job.error_at(
                        v.span().start,
                        format!("attribute `{name}` is a {b:?} here but a {a:?} elsewhere"),
                    ));
                }
            };
            ty = Some(t);
            values.push(value);
        }
        let ty = ty.unwrap_or(Ty::Int);
        if ty == Ty::Float {
            for v in &mut values {
                if let Value::Int(i) = *v {
                    *v = Value::Float(i as f64);
                }
            }
        }
        out.push(Attribute { name, ty, values });
    }
    Ok(out)
}
