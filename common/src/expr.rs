//! Typed constraint expressions: `count(boat) <= 2 && (count(boat) < 2 || at(human) == boat)`.
//!
//! evalexpr parses the text; this module type-checks its operator tree against the
//! task's vocabulary and lowers it into a small typed tree. We do not evaluate with
//! evalexpr itself because the planner evaluates millions of (state, operation)
//! pairs, and evalexpr's dynamically typed values (strings, heap tuples, context
//! look-ups by name) cost about a microsecond each; the typed tree costs tens of
//! nanoseconds and rejects ill-typed constraints before any state is enumerated.

use std::collections::BTreeMap;

use evalexpr::{DefaultNumericTypes, Operator};
use thiserror::Error;

type EvalNode = evalexpr::Node<DefaultNumericTypes>;

/// The static type of an expression.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ty {
    /// `true` / `false`.
    Bool,
    /// Whole numbers (`count(boat)`, `height(gray)`).
    Int,
    /// Real numbers (entity or position attributes such as `radius`).
    Float,
    /// One of the task's entities.
    Entity,
    /// One of the task's positions.
    Position,
    /// A word (a string attribute such as `colour = "red"`): compared with
    /// `==` and `!=` only.
    Str,
}

impl Ty {
    fn name(self) -> &'static str {
        match self {
            Ty::Bool => "bool",
            Ty::Int => "int",
            Ty::Float => "float",
            Ty::Entity => "entity",
            Ty::Position => "position",
            Ty::Str => "string",
        }
    }
    fn is_numeric(self) -> bool {
        matches!(self, Ty::Int | Ty::Float)
    }
}

/// A runtime value; entities and positions are indices into the task's lists.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Value {
    /// A truth value.
    Bool(bool),
    /// A whole number.
    Int(i64),
    /// A real number.
    Float(f64),
    /// An entity index.
    Entity(u16),
    /// A position index.
    Position(u16),
    /// A word, as its index in [`Vocabulary::strings`].
    Str(u32),
}

impl Value {
    fn as_f64(self) -> f64 {
        match self {
            Value::Int(i) => i as f64,
            Value::Float(f) => f,
            Value::Bool(b) => f64::from(u8::from(b)),
            Value::Entity(i) | Value::Position(i) => f64::from(i),
            Value::Str(i) => f64::from(i),
        }
    }
}

/// The variables an operation binds: the moved entity, its source and destination.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Var {
    /// `entity`: the entity the operation moves.
    Entity,
    /// `from`: the position the entity leaves.
    From,
    /// `to`: the position the entity goes to.
    To,
}

/// Values bound to [`Var`]s while an operation is checked.
#[derive(Clone, Copy, Debug)]
pub struct Bindings {
    /// The moved entity.
    pub entity: u16,
    /// Its current position.
    pub from: u16,
    /// Its destination.
    pub to: u16,
}

/// What a compiled expression may read: the task's static facts.
#[derive(Clone, Debug, Default)]
pub struct Vocabulary {
    /// Entity names, in declaration order.
    pub entities: Vec<String>,
    /// Position names, in declaration order.
    pub positions: Vec<String>,
    /// `adjacent[p * n + q]`: whether `adjacent(p, q)` holds.
    pub adjacent: Vec<bool>,
    /// Numeric or boolean attributes of entities, e.g. `radius`.
    pub entity_attrs: Vec<Attribute>,
    /// Numeric or boolean attributes of positions, e.g. `impassable`.
    pub position_attrs: Vec<Attribute>,
    /// Named sub-expressions (`[define]`): a name used in an expression
    /// stands for its text, read in the scope of the expression that uses it.
    pub defines: BTreeMap<String, String>,
    /// Every word a string attribute holds, each once: [`Value::Str`] indexes it.
    pub strings: Vec<String>,
    /// Per entity, the kind of interchangeable pieces it belongs to, if any
    /// (empty: none has one). Expressions cannot name such a member: a rule
    /// that tells members apart would count one multiset state as several.
    pub kinds: Vec<Option<String>>,
}

impl Vocabulary {
    /// An attribute's value as a template writes it (`red`, `3`, `0.03`):
    /// `who`'s attribute `name`, the operation moving `entity` from `from`
    /// to `to`; empty where there is none (the template was checked).
    pub fn attribute_text(
        &self,
        who: crate::template::Who,
        name: &str,
        entity: u8,
        from: u8,
        to: u8,
    ) -> String {
        use crate::template::Who;
        let (attrs, owner) = match who {
            Who::Entity => (&self.entity_attrs, entity),
            Who::From => (&self.position_attrs, from),
            Who::To => (&self.position_attrs, to),
        };
        let Some(value) = attrs
            .iter()
            .find(|a| a.name == name)
            .and_then(|a| a.values.get(usize::from(owner)))
        else {
            return String::new();
        };
        match *value {
            Value::Str(i) => self.strings.get(i as usize).cloned().unwrap_or_default(),
            Value::Int(i) => i.to_string(),
            Value::Float(f) => f.to_string(),
            Value::Bool(b) => b.to_string(),
            Value::Entity(i) => self
                .entities
                .get(usize::from(i))
                .cloned()
                .unwrap_or_default(),
            Value::Position(i) => self
                .positions
                .get(usize::from(i))
                .cloned()
                .unwrap_or_default(),
        }
    }
}

/// A named attribute with one value per entity (or per position).
#[derive(Clone, Debug)]
pub struct Attribute {
    /// The name, callable as a function: `radius(gray)`.
    pub name: String,
    /// The type shared by all values.
    pub ty: Ty,
    /// One value per entity (or position), in declaration order.
    pub values: Vec<Value>,
}

/// The symbolic state an expression reads, as dense per-entity / per-position arrays.
#[derive(Clone, Copy, Debug)]
pub struct StateView<'a> {
    /// Position index of every entity.
    pub position_of: &'a [u8],
    /// Stack level of every entity (0 = bottom; 0 for sets).
    pub level_of: &'a [u8],
    /// Number of entities at every position.
    pub count: &'a [u8],
    /// Top entity of every position, [`StateView::EMPTY`] when empty.
    pub top: &'a [u8],
}

impl StateView<'_> {
    /// Marker in [`StateView::top`] for an empty position.
    pub const EMPTY: u8 = u8::MAX;
}

/// What the expression is allowed to read; decided by where it appears in the job file.
#[derive(Clone, Copy, Debug)]
pub struct Scope {
    /// Whether state functions (`at`, `count`, `top`, ...) may be used.
    pub reads_state: bool,
    /// Whether `entity`, `from` and `to` are bound.
    pub binds_operation: bool,
}

/// evalexpr reads an integer literal too large for an `i64` as a float, so
/// `count(x) == 9223372036854775808` would silently compare floats: refuse it.
fn check_integer_literals(text: &str) -> Result<(), ExprError> {
    let bytes = text.as_bytes();
    let mut i = 0;
    while i < bytes.len() {
        let starts_number = bytes[i].is_ascii_digit()
            && (i == 0
                || !(bytes[i - 1].is_ascii_alphanumeric() || matches!(bytes[i - 1], b'_' | b'.')));
        if !starts_number {
            i += 1;
            continue;
        }
        let start = i;
        while i < bytes.len() && bytes[i].is_ascii_digit() {
            i += 1;
        }
        let is_float = i < bytes.len() && matches!(bytes[i], b'.' | b'e' | b'E');
        let digits = &text[start..i];
        if !is_float && digits.parse::<i64>().is_err() {
            return Err(ExprError::Parse(format!(
                "{digits} does not fit a 64-bit integer (at most {})",
                i64::MAX
            )));
        }
    }
    Ok(())
}

/// Why an expression was rejected.
#[derive(Debug, Error, PartialEq)]
pub enum ExprError {
    /// evalexpr could not parse the text.
    #[error("cannot parse: {0}")]
    Parse(String),
    /// An identifier names no entity, position or variable.
    #[error("unknown name `{name}`; entities: {entities}; positions: {positions}{vars}")]
    UnknownName {
        /// The unknown identifier.
        name: String,
        /// The task's entities, comma separated.
        entities: String,
        /// The task's positions, comma separated.
        positions: String,
        /// The bound variables, if any.
        vars: String,
    },
    /// A function name is neither built in nor an attribute.
    #[error("unknown function `{0}`; built-ins: {BUILTINS_HELP}; attributes: {1}")]
    UnknownFunction(String, String),
    /// Operands do not fit the operator or function.
    #[error("type error: {0}")]
    Type(String),
    /// A construct the constraint language leaves out (assignment, `;`, strings, ...).
    #[error("not supported in constraints: {0}")]
    Unsupported(String),
    /// `at`, `count`, ... used where no state exists (an operation's `only` filter).
    #[error("`{0}` reads the state, which this expression cannot see (use `requires` instead)")]
    NeedsState(String),
    /// `entity`, `from`, `to` used outside an operation.
    #[error("`{0}` is only bound in operation and transition constraints")]
    NeedsOperation(String),
    /// An identifier names a member of a kind of interchangeable pieces.
    #[error(
        "`{name}` is one of the interchangeable `{kind}` pieces, which expressions cannot tell apart; read what they share instead (an attribute such as `side(top(a1)) == \"x\"`, or `count(...)` of a position only they use)"
    )]
    KindMember {
        /// The member.
        name: String,
        /// Its kind.
        kind: String,
    },
    /// A `[define]` used here fails where it is used.
    #[error("in `{name}` ([define]): {error}")]
    InDefine {
        /// The define.
        name: String,
        /// Why.
        error: Box<ExprError>,
    },
    /// A `[define]` that uses itself, directly or through others.
    #[error("[define] `{0}` uses itself ({1}); a define may use others, not itself")]
    DefineCycle(String, String),
    /// More operators or deeper parentheses than an expression may have.
    #[error(
        "the expression is too large: {0}; split it into several named constraints (each must hold)"
    )]
    TooLarge(String),
}

/// Most operators an expression may hold (`&&`, `<=`, `!`, `-`, ... each count one).
pub const MAX_OPERATORS: usize = 256;
/// Deepest nesting of parentheses.
pub const MAX_NESTING: usize = 64;

/// Bounds an expression's size before any parser sees it: the lowering and the
/// evaluation recurse once per operator, so a generated constraint of thousands
/// of terms would overflow the stack instead of failing. Hand-written
/// constraints stay far below these bounds; longer ones split into several
/// named constraints, which must all hold.
pub fn check_size(text: &str) -> Result<(), ExprError> {
    operators_in(text).map(|_| ())
}

/// The operators `text` holds, refused past the bounds of [`check_size`].
fn operators_in(text: &str) -> Result<usize, ExprError> {
    let (mut operators, mut depth, mut deepest) = (0usize, 0usize, 0usize);
    let chars: Vec<char> = text.chars().collect();
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        let pair = chars.get(i + 1).copied();
        match c {
            '(' => {
                depth += 1;
                deepest = deepest.max(depth);
            }
            ')' => depth = depth.saturating_sub(1),
            '&' | '|' | '=' | '!' | '<' | '>' | '+' | '-' | '*' | '/' | '%' | '^' | ',' => {
                operators += 1;
                // Two-character operators count once.
                if matches!(
                    (c, pair),
                    ('&', Some('&')) | ('|', Some('|')) | (_, Some('='))
                ) && c != ','
                {
                    i += 1;
                }
            }
            _ => {}
        }
        i += 1;
    }
    if operators > MAX_OPERATORS {
        return Err(ExprError::TooLarge(format!(
            "{operators} operators, at most {MAX_OPERATORS}"
        )));
    }
    if deepest > MAX_NESTING {
        return Err(ExprError::TooLarge(format!(
            "parentheses nested {deepest} deep, at most {MAX_NESTING}"
        )));
    }
    Ok(operators)
}

/// Most operators an expression may hold with its defines expanded: the
/// bound that keeps the recursion of lowering and evaluation shallow.
pub const MAX_EXPANDED_OPERATORS: usize = 4 * MAX_OPERATORS;

/// Why evaluating a well-typed expression failed for one state.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum EvalError {
    /// `top(p)` or `bottom(p)` of an empty position.
    #[error("`{0}` of the empty position `{1}` (guard it with `is_empty`)")]
    EmptyPosition(&'static str, String),
    /// Integer division or remainder by zero.
    #[error("division by zero")]
    DivisionByZero,
    /// An integer result outside the 64-bit range.
    #[error("integer overflow in `{0}` (results must stay within +-9223372036854775807)")]
    Overflow(&'static str),
}

const BUILTINS_HELP: &str = "at(e), is_at(e, p), count(p), is_empty(p), top(p), bottom(p), \
is_top(e), height(e), on(a, b), adjacent(p, q), abs(x), min(x, y), max(x, y)";

#[derive(Clone, Copy, Debug)]
enum Builtin {
    At,
    IsAt,
    Count,
    IsEmpty,
    Top,
    Bottom,
    IsTop,
    Height,
    On,
    Adjacent,
    Abs,
    Min,
    Max,
    EntityAttr(u16),
    PositionAttr(u16),
}

#[derive(Clone, Copy, Debug)]
enum CmpOp {
    Eq,
    Ne,
    Lt,
    Le,
    Gt,
    Ge,
}

#[derive(Clone, Copy, Debug)]
enum ArithOp {
    Add,
    Sub,
    Mul,
    Div,
    Rem,
}

#[derive(Clone, Debug)]
enum Node {
    Const(Value),
    Var(Var),
    Not(Box<Node>),
    Neg(Box<Node>),
    And(Box<Node>, Box<Node>),
    Or(Box<Node>, Box<Node>),
    Cmp(CmpOp, Box<Node>, Box<Node>),
    Arith(ArithOp, bool, Box<Node>, Box<Node>),
    Call(Builtin, Vec<Node>),
}

/// A type-checked expression, ready to evaluate against states.
#[derive(Clone, Debug)]
pub struct Expr {
    root: Node,
    ty: Ty,
}

/// Everything an evaluation reads.
#[derive(Clone, Copy, Debug)]
pub struct Env<'a> {
    /// The static facts.
    pub vocabulary: &'a Vocabulary,
    /// The state, if the scope reads one.
    pub state: Option<StateView<'a>>,
    /// The operation's bindings, if the scope binds them.
    pub bindings: Option<Bindings>,
}

impl Expr {
    /// Parses, type-checks and lowers `text`; the result must have type `expect`.
    pub fn compile(
        text: &str,
        vocabulary: &Vocabulary,
        scope: Scope,
        expect: Ty,
    ) -> Result<Expr, ExprError> {
        let operators = operators_in(text)?;
        check_integer_literals(text)?;
        let tree = evalexpr::build_operator_tree::<DefaultNumericTypes>(text)
            .map_err(|e| ExprError::Parse(e.to_string()))?;
        let lowering = Lowering {
            vocabulary,
            scope,
            expanding: std::cell::RefCell::new(Vec::new()),
            operators: std::cell::Cell::new(operators),
        };
        let (root, ty) = lowering.lower(&tree)?;
        if ty != expect {
            return Err(ExprError::Type(format!(
                "the expression has type {}, but a {} is needed here",
                ty.name(),
                expect.name()
            )));
        }
        Ok(Expr { root, ty })
    }

    /// The static type of the expression.
    pub fn ty(&self) -> Ty {
        self.ty
    }

    /// Evaluates a boolean expression.
    pub fn holds(&self, env: &Env<'_>) -> Result<bool, EvalError> {
        match eval(&self.root, env)? {
            Value::Bool(b) => Ok(b),
            // Compile-time checking guarantees a boolean root; anything else is a bug.
            other => unreachable!("boolean expression evaluated to {other:?}"),
        }
    }
}

struct Lowering<'a> {
    vocabulary: &'a Vocabulary,
    scope: Scope,
    /// The defines being expanded, outermost first (to refuse a cycle).
    expanding: std::cell::RefCell<Vec<String>>,
    /// Operators so far, defines' included.
    operators: std::cell::Cell<usize>,
}

impl Lowering<'_> {
    fn lower(&self, node: &EvalNode) -> Result<(Node, Ty), ExprError> {
        let children = node.children();
        match node.operator() {
            Operator::RootNode => match children {
                [only] => self.lower(only),
                [] => Err(ExprError::Parse("the expression is empty".into())),
                _ => Err(ExprError::Unsupported(
                    "several expressions in a row".into(),
                )),
            },
            Operator::Const { value } => match value {
                evalexpr::Value::Boolean(b) => Ok((Node::Const(Value::Bool(*b)), Ty::Bool)),
                evalexpr::Value::Int(i) => Ok((Node::Const(Value::Int(*i)), Ty::Int)),
                evalexpr::Value::Float(f) => Ok((Node::Const(Value::Float(*f)), Ty::Float)),
                // A word is one some string attribute holds: any other is a typo.
                evalexpr::Value::String(s) => {
                    match self.vocabulary.strings.iter().position(|w| w == s) {
                        Some(i) => Ok((Node::Const(Value::Str(i as u32)), Ty::Str)),
                        None if self.vocabulary.strings.is_empty() => {
                            Err(ExprError::Unsupported(format!(
                                "the string literal \"{s}\" (name entities and positions without quotes; words are for string attributes, and this task has none)"
                            )))
                        }
                        None => Err(ExprError::Type(format!(
                            "no string attribute holds \"{s}\"; the words they hold: {}",
                            self.vocabulary.strings.join(", ")
                        ))),
                    }
                }
                evalexpr::Value::Tuple(_) | evalexpr::Value::Empty => {
                    Err(ExprError::Unsupported("tuples and empty values".into()))
                }
            },
            Operator::VariableIdentifierRead { identifier } => self.identifier(identifier),
            Operator::FunctionIdentifier { identifier } => self.call(identifier, children),
            Operator::Not => {
                let (inner, ty) = self.unary(children)?;
                expect_ty("`!`", ty, Ty::Bool)?;
                Ok((Node::Not(Box::new(inner)), Ty::Bool))
            }
            Operator::Neg => {
                let (inner, ty) = self.unary(children)?;
                if !ty.is_numeric() {
                    return Err(ExprError::Type(format!("cannot negate a {}", ty.name())));
                }
                Ok((Node::Neg(Box::new(inner)), ty))
            }
            Operator::And | Operator::Or => {
                let ((a, ta), (b, tb)) = self.binary(children)?;
                let what = if matches!(node.operator(), Operator::And) {
                    "`&&`"
                } else {
                    "`||`"
                };
                expect_ty(what, ta, Ty::Bool)?;
                expect_ty(what, tb, Ty::Bool)?;
                let (a, b) = (Box::new(a), Box::new(b));
                Ok(if matches!(node.operator(), Operator::And) {
                    (Node::And(a, b), Ty::Bool)
                } else {
                    (Node::Or(a, b), Ty::Bool)
                })
            }
            Operator::Eq
            | Operator::Neq
            | Operator::Lt
            | Operator::Leq
            | Operator::Gt
            | Operator::Geq => {
                let op = match node.operator() {
                    Operator::Eq => CmpOp::Eq,
                    Operator::Neq => CmpOp::Ne,
                    Operator::Lt => CmpOp::Lt,
                    Operator::Leq => CmpOp::Le,
                    Operator::Gt => CmpOp::Gt,
                    _ => CmpOp::Ge,
                };
                let ((a, ta), (b, tb)) = self.binary(children)?;
                let ordered = !matches!(op, CmpOp::Eq | CmpOp::Ne);
                let fits = if ordered {
                    ta.is_numeric() && tb.is_numeric()
                } else {
                    ta == tb || (ta.is_numeric() && tb.is_numeric())
                };
                if !fits {
                    return Err(ExprError::Type(format!(
                        "cannot compare a {} with a {}{}",
                        ta.name(),
                        tb.name(),
                        if ordered && ta == tb {
                            " by order (only numbers are ordered)"
                        } else {
                            ""
                        }
                    )));
                }
                Ok((Node::Cmp(op, Box::new(a), Box::new(b)), Ty::Bool))
            }
            Operator::Add | Operator::Sub | Operator::Mul | Operator::Div | Operator::Mod => {
                let op = match node.operator() {
                    Operator::Add => ArithOp::Add,
                    Operator::Sub => ArithOp::Sub,
                    Operator::Mul => ArithOp::Mul,
                    Operator::Div => ArithOp::Div,
                    _ => ArithOp::Rem,
                };
                let ((a, ta), (b, tb)) = self.binary(children)?;
                if !ta.is_numeric() || !tb.is_numeric() {
                    return Err(ExprError::Type(format!(
                        "arithmetic needs numbers, found a {} and a {}",
                        ta.name(),
                        tb.name()
                    )));
                }
                let float = ta == Ty::Float || tb == Ty::Float;
                let ty = if float { Ty::Float } else { Ty::Int };
                Ok((Node::Arith(op, float, Box::new(a), Box::new(b)), ty))
            }
            Operator::Tuple => Err(ExprError::Unsupported(
                "a comma outside a function call".into(),
            )),
            Operator::Exp => Err(ExprError::Unsupported("`^`".into())),
            Operator::Chain => Err(ExprError::Unsupported("`;`".into())),
            other => Err(ExprError::Unsupported(format!("the operator `{other}`"))),
        }
    }

    fn unary(&self, children: &[EvalNode]) -> Result<(Node, Ty), ExprError> {
        match children {
            [only] => self.lower(only),
            _ => Err(ExprError::Parse(
                "an operator is missing its operand".into(),
            )),
        }
    }

    #[allow(clippy::type_complexity)] // reason: a pair of (node, type) pairs reads clearer than a struct here
    fn binary(&self, children: &[EvalNode]) -> Result<((Node, Ty), (Node, Ty)), ExprError> {
        match children {
            [a, b] => Ok((self.lower(a)?, self.lower(b)?)),
            _ => Err(ExprError::Parse("an operator is missing an operand".into())),
        }
    }

    fn identifier(&self, name: &str) -> Result<(Node, Ty), ExprError> {
        let var = match name {
            "entity" => Some((Var::Entity, Ty::Entity)),
            "from" => Some((Var::From, Ty::Position)),
            "to" => Some((Var::To, Ty::Position)),
            _ => None,
        };
        if let Some((var, ty)) = var {
            if !self.scope.binds_operation {
                return Err(ExprError::NeedsOperation(name.to_string()));
            }
            return Ok((Node::Var(var), ty));
        }
        if let Some(i) = self.vocabulary.entities.iter().position(|e| e == name) {
            if let Some(Some(kind)) = self.vocabulary.kinds.get(i) {
                return Err(ExprError::KindMember {
                    name: name.to_string(),
                    kind: kind.clone(),
                });
            }
            return Ok((Node::Const(Value::Entity(i as u16)), Ty::Entity));
        }
        if let Some(i) = self.vocabulary.positions.iter().position(|p| p == name) {
            return Ok((Node::Const(Value::Position(i as u16)), Ty::Position));
        }
        if let Some(text) = self.vocabulary.defines.get(name) {
            return self.define(name, text);
        }
        Err(ExprError::UnknownName {
            name: name.to_string(),
            entities: self.vocabulary.entities.join(", "),
            positions: self.vocabulary.positions.join(", "),
            vars: if self.scope.binds_operation {
                "; variables: entity, from, to".into()
            } else {
                String::new()
            },
        })
    }

    /// A define's text, lowered where it is used (its scope is the user's).
    fn define(&self, name: &str, text: &str) -> Result<(Node, Ty), ExprError> {
        let within = |error: ExprError| ExprError::InDefine {
            name: name.to_string(),
            error: Box::new(error),
        };
        if self.expanding.borrow().iter().any(|d| d == name) {
            let mut path = self.expanding.borrow().clone();
            path.push(name.to_string());
            return Err(ExprError::DefineCycle(name.to_string(), path.join(" -> ")));
        }
        let operators = self.operators.get() + operators_in(text).map_err(within)?;
        if operators > MAX_EXPANDED_OPERATORS {
            return Err(ExprError::TooLarge(format!(
                "{operators} operators with its defines expanded, at most {MAX_EXPANDED_OPERATORS}"
            )));
        }
        self.operators.set(operators);
        check_integer_literals(text).map_err(within)?;
        let tree = evalexpr::build_operator_tree::<DefaultNumericTypes>(text)
            .map_err(|e| within(ExprError::Parse(e.to_string())))?;
        self.expanding.borrow_mut().push(name.to_string());
        let lowered = self.lower(&tree);
        self.expanding.borrow_mut().pop();
        // A cycle or size error deeper down is said once, not wrapped per level.
        lowered.map_err(|e| match e {
            ExprError::DefineCycle(..) | ExprError::TooLarge(_) | ExprError::InDefine { .. } => e,
            e => within(e),
        })
    }

    fn call(&self, name: &str, children: &[EvalNode]) -> Result<(Node, Ty), ExprError> {
        let args = self.arguments(children)?;
        let types: Vec<Ty> = args.iter().map(|(_, t)| *t).collect();
        let nodes: Vec<Node> = args.into_iter().map(|(n, _)| n).collect();
        let signature = |params: &[Ty]| -> Result<(), ExprError> {
            if types.len() != params.len() || types.iter().zip(params).any(|(a, b)| a != b) {
                let want: Vec<&str> = params.iter().map(|t| t.name()).collect();
                let got: Vec<&str> = types.iter().map(|t| t.name()).collect();
                return Err(ExprError::Type(format!(
                    "`{name}` takes ({}), not ({})",
                    want.join(", "),
                    got.join(", ")
                )));
            }
            Ok(())
        };
        use Ty::{Bool, Entity as E, Int, Position as P};
        let (builtin, ty, reads_state) = match name {
            "at" => (signature(&[E]).map(|_| Builtin::At)?, P, true),
            "is_at" => (signature(&[E, P]).map(|_| Builtin::IsAt)?, Bool, true),
            "count" => (signature(&[P]).map(|_| Builtin::Count)?, Int, true),
            "is_empty" => (signature(&[P]).map(|_| Builtin::IsEmpty)?, Bool, true),
            "top" => (signature(&[P]).map(|_| Builtin::Top)?, E, true),
            "bottom" => (signature(&[P]).map(|_| Builtin::Bottom)?, E, true),
            "is_top" => (signature(&[E]).map(|_| Builtin::IsTop)?, Bool, true),
            "height" => (signature(&[E]).map(|_| Builtin::Height)?, Int, true),
            "on" => (signature(&[E, E]).map(|_| Builtin::On)?, Bool, true),
            "adjacent" => (signature(&[P, P]).map(|_| Builtin::Adjacent)?, Bool, false),
            "abs" | "min" | "max" => {
                let arity = if name == "abs" { 1 } else { 2 };
                if types.len() != arity || !types.iter().all(|t| t.is_numeric()) {
                    return Err(ExprError::Type(format!("`{name}` takes {arity} number(s)")));
                }
                let ty = if types.contains(&Ty::Float) {
                    Ty::Float
                } else {
                    Ty::Int
                };
                let b = match name {
                    "abs" => Builtin::Abs,
                    "min" => Builtin::Min,
                    _ => Builtin::Max,
                };
                (b, ty, false)
            }
            _ => {
                let v = self.vocabulary;
                let of_entities = v.entity_attrs.iter().position(|a| a.name == name);
                let of_positions = v.position_attrs.iter().position(|a| a.name == name);
                // An attribute may be declared on entities and on positions
                // alike (`colour`): the argument's type says which.
                let on_position = of_positions.is_some() && (of_entities.is_none() || types == [P]);
                if let (Some(i), true) = (of_positions, on_position) {
                    signature(&[P])?;
                    (
                        Builtin::PositionAttr(i as u16),
                        v.position_attrs[i].ty,
                        false,
                    )
                } else if let Some(i) = of_entities {
                    signature(&[E])?;
                    (Builtin::EntityAttr(i as u16), v.entity_attrs[i].ty, false)
                } else {
                    let attrs: Vec<&str> = v
                        .entity_attrs
                        .iter()
                        .chain(&v.position_attrs)
                        .map(|a| a.name.as_str())
                        .collect();
                    return Err(ExprError::UnknownFunction(
                        name.to_string(),
                        if attrs.is_empty() {
                            "none".into()
                        } else {
                            attrs.join(", ")
                        },
                    ));
                }
            }
        };
        if reads_state && !self.scope.reads_state {
            return Err(ExprError::NeedsState(name.to_string()));
        }
        Ok((Node::Call(builtin, nodes), ty))
    }

    /// A call's argument list: evalexpr gives `f(a, b)` one child, a tuple, or a
    /// root node wrapping it; `f(a)` the argument itself.
    fn arguments(&self, children: &[EvalNode]) -> Result<Vec<(Node, Ty)>, ExprError> {
        let [arg] = children else {
            return Err(ExprError::Parse("a function call without arguments".into()));
        };
        let mut arg = arg;
        while matches!(arg.operator(), Operator::RootNode) && arg.children().len() == 1 {
            arg = &arg.children()[0];
        }
        match arg.operator() {
            Operator::Tuple => arg.children().iter().map(|c| self.lower(c)).collect(),
            Operator::RootNode if arg.children().is_empty() => Ok(Vec::new()),
            _ => Ok(vec![self.lower(arg)?]),
        }
    }
}

fn expect_ty(what: &str, got: Ty, want: Ty) -> Result<(), ExprError> {
    if got == want {
        Ok(())
    } else {
        Err(ExprError::Type(format!(
            "{what} needs a {}, found a {}",
            want.name(),
            got.name()
        )))
    }
}

fn eval(node: &Node, env: &Env<'_>) -> Result<Value, EvalError> {
    Ok(match node {
        Node::Const(v) => *v,
        Node::Var(var) => {
            // Scope checking at compile time guarantees bindings where variables appear.
            let b = env.bindings.expect("operation variables need bindings");
            match var {
                Var::Entity => Value::Entity(b.entity),
                Var::From => Value::Position(b.from),
                Var::To => Value::Position(b.to),
            }
        }
        Node::Not(a) => Value::Bool(!as_bool(eval(a, env)?)),
        Node::Neg(a) => match eval(a, env)? {
            Value::Int(i) => Value::Int(i.checked_neg().ok_or(EvalError::Overflow("-"))?),
            v => Value::Float(-v.as_f64()),
        },
        Node::And(a, b) => Value::Bool(as_bool(eval(a, env)?) && as_bool(eval(b, env)?)),
        Node::Or(a, b) => Value::Bool(as_bool(eval(a, env)?) || as_bool(eval(b, env)?)),
        Node::Cmp(op, a, b) => {
            let (x, y) = (eval(a, env)?, eval(b, env)?);
            let ord = match (x, y) {
                (Value::Int(i), Value::Int(j)) => i.cmp(&j),
                (Value::Bool(i), Value::Bool(j)) => i.cmp(&j),
                (Value::Entity(i), Value::Entity(j)) | (Value::Position(i), Value::Position(j)) => {
                    i.cmp(&j)
                }
                (Value::Str(i), Value::Str(j)) => i.cmp(&j),
                _ => x.as_f64().total_cmp(&y.as_f64()),
            };
            Value::Bool(match op {
                CmpOp::Eq => ord.is_eq(),
                CmpOp::Ne => ord.is_ne(),
                CmpOp::Lt => ord.is_lt(),
                CmpOp::Le => ord.is_le(),
                CmpOp::Gt => ord.is_gt(),
                CmpOp::Ge => ord.is_ge(),
            })
        }
        Node::Arith(op, float, a, b) => {
            let (x, y) = (eval(a, env)?, eval(b, env)?);
            if *float {
                let (x, y) = (x.as_f64(), y.as_f64());
                Value::Float(match op {
                    ArithOp::Add => x + y,
                    ArithOp::Sub => x - y,
                    ArithOp::Mul => x * y,
                    ArithOp::Div => x / y,
                    ArithOp::Rem => x % y,
                })
            } else {
                let (Value::Int(x), Value::Int(y)) = (x, y) else {
                    unreachable!("integer arithmetic on non-integers")
                };
                let (result, symbol) = match op {
                    ArithOp::Add => (x.checked_add(y), "+"),
                    ArithOp::Sub => (x.checked_sub(y), "-"),
                    ArithOp::Mul => (x.checked_mul(y), "*"),
                    ArithOp::Div | ArithOp::Rem if y == 0 => {
                        return Err(EvalError::DivisionByZero);
                    }
                    // i64::MIN / -1 is the one other way to leave the range.
                    ArithOp::Div => (x.checked_div(y), "/"),
                    ArithOp::Rem => (x.checked_rem(y), "%"),
                };
                Value::Int(result.ok_or(EvalError::Overflow(symbol))?)
            }
        }
        Node::Call(builtin, args) => call(*builtin, args, env)?,
    })
}

fn as_bool(v: Value) -> bool {
    matches!(v, Value::Bool(true))
}

fn entity(v: Value) -> usize {
    match v {
        Value::Entity(i) | Value::Position(i) => usize::from(i),
        _ => unreachable!("type checking guarantees an index"),
    }
}

fn call(builtin: Builtin, args: &[Node], env: &Env<'_>) -> Result<Value, EvalError> {
    let arg = |i: usize| eval(&args[i], env);
    let state = || env.state.expect("scope checking guarantees a state");
    let vocabulary = env.vocabulary;
    Ok(match builtin {
        Builtin::At => Value::Position(u16::from(state().position_of[entity(arg(0)?)])),
        Builtin::IsAt => {
            let (e, p) = (entity(arg(0)?), entity(arg(1)?));
            Value::Bool(usize::from(state().position_of[e]) == p)
        }
        Builtin::Count => Value::Int(i64::from(state().count[entity(arg(0)?)])),
        Builtin::IsEmpty => Value::Bool(state().count[entity(arg(0)?)] == 0),
        Builtin::Top | Builtin::Bottom => {
            let p = entity(arg(0)?);
            let s = state();
            if s.count[p] == 0 {
                let which = if matches!(builtin, Builtin::Top) {
                    "top"
                } else {
                    "bottom"
                };
                return Err(EvalError::EmptyPosition(
                    which,
                    vocabulary.positions[p].clone(),
                ));
            }
            if matches!(builtin, Builtin::Top) {
                Value::Entity(u16::from(s.top[p]))
            } else {
                let e = (0..s.position_of.len())
                    .find(|&e| usize::from(s.position_of[e]) == p && s.level_of[e] == 0)
                    .unwrap_or(usize::from(s.top[p]));
                Value::Entity(e as u16)
            }
        }
        Builtin::IsTop => {
            let e = entity(arg(0)?);
            let s = state();
            Value::Bool(usize::from(s.top[usize::from(s.position_of[e])]) == e)
        }
        Builtin::Height => Value::Int(i64::from(state().level_of[entity(arg(0)?)])),
        Builtin::On => {
            let (a, b) = (entity(arg(0)?), entity(arg(1)?));
            let s = state();
            Value::Bool(s.position_of[a] == s.position_of[b] && s.level_of[a] == s.level_of[b] + 1)
        }
        Builtin::Adjacent => {
            let (p, q) = (entity(arg(0)?), entity(arg(1)?));
            Value::Bool(vocabulary.adjacent[p * vocabulary.positions.len() + q])
        }
        Builtin::Abs => match arg(0)? {
            Value::Int(i) => Value::Int(i.checked_abs().ok_or(EvalError::Overflow("abs"))?),
            v => Value::Float(v.as_f64().abs()),
        },
        Builtin::Min | Builtin::Max => {
            let (x, y) = (arg(0)?, arg(1)?);
            let pick_x = (x.as_f64() <= y.as_f64()) == matches!(builtin, Builtin::Min);
            match (x, y) {
                (Value::Int(_), Value::Int(_)) => {
                    if pick_x {
                        x
                    } else {
                        y
                    }
                }
                _ => Value::Float(if pick_x { x.as_f64() } else { y.as_f64() }),
            }
        }
        Builtin::EntityAttr(i) => vocabulary.entity_attrs[usize::from(i)].values[entity(arg(0)?)],
        Builtin::PositionAttr(i) => {
            vocabulary.position_attrs[usize::from(i)].values[entity(arg(0)?)]
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn river() -> Vocabulary {
        let n = 3;
        let mut adjacent = vec![false; n * n];
        for (p, q) in [(0, 1), (1, 2)] {
            adjacent[p * n + q] = true;
            adjacent[q * n + p] = true;
        }
        Vocabulary {
            entities: ["human", "sheep", "wolf", "grass"]
                .map(String::from)
                .to_vec(),
            positions: ["red_land", "boat", "green_land"]
                .map(String::from)
                .to_vec(),
            adjacent,
            defines: BTreeMap::new(),
            strings: Vec::new(),
            kinds: Vec::new(),
            entity_attrs: vec![Attribute {
                name: "weight".into(),
                ty: Ty::Float,
                values: vec![
                    Value::Float(70.0),
                    Value::Float(40.0),
                    Value::Float(30.0),
                    Value::Float(1.0),
                ],
            }],
            position_attrs: vec![],
        }
    }

    const STATE: Scope = Scope {
        reads_state: true,
        binds_operation: false,
    };
    const OPERATION: Scope = Scope {
        reads_state: true,
        binds_operation: true,
    };

    fn holds(text: &str, position_of: &[u8], scope: Scope, bindings: Option<Bindings>) -> bool {
        let v = river();
        let expr = Expr::compile(text, &v, scope, Ty::Bool).expect(text);
        let mut count = [0u8; 3];
        let mut top = [StateView::EMPTY; 3];
        let mut level = [0u8; 4];
        for (e, &p) in position_of.iter().enumerate() {
            level[e] = count[usize::from(p)];
            count[usize::from(p)] += 1;
            top[usize::from(p)] = e as u8;
        }
        let state = StateView {
            position_of,
            level_of: &level,
            count: &count,
            top: &top,
        };
        expr.holds(&Env {
            vocabulary: &v,
            state: Some(state),
            bindings,
        })
        .expect("evaluates")
    }

    #[test]
    fn integer_literals_beyond_i64_are_refused_not_read_as_floats() {
        assert!(check_integer_literals("count(x) == 9223372036854775807").is_ok());
        assert!(check_integer_literals("x1 + 2.5e40 + 10000000000000000000.0").is_ok());
        let err = check_integer_literals("count(x) == 9223372036854775808").expect_err("too large");
        assert!(
            err.to_string().contains("does not fit a 64-bit integer"),
            "{err}"
        );
    }

    #[test]
    fn river_safety_and_capacity() {
        let safety = "(at(sheep) != at(wolf) && at(sheep) != at(grass)) || at(human) == at(sheep)";
        assert!(holds(safety, &[0, 0, 0, 0], STATE, None));
        assert!(!holds(safety, &[0, 1, 1, 0], STATE, None));
        let capacity = "count(boat) <= 2 && (count(boat) < 2 || is_at(human, boat))";
        assert!(!holds(capacity, &[0, 1, 1, 1], STATE, None));
        assert!(holds(capacity, &[1, 1, 0, 0], STATE, None));
        assert!(!holds(capacity, &[0, 1, 1, 0], STATE, None));
    }

    #[test]
    fn operation_variables_and_functions() {
        let b = Some(Bindings {
            entity: 1,
            from: 0,
            to: 1,
        });
        assert!(holds(
            "adjacent(from, to) && entity == sheep",
            &[0, 0, 2, 2],
            OPERATION,
            b
        ));
        assert!(holds(
            "weight(entity) < weight(human) / 1.5",
            &[0, 0, 0, 0],
            OPERATION,
            b
        ));
        assert!(holds(
            "max(count(red_land), 1) == 4 && abs(-2) == 2",
            &[0, 0, 0, 0],
            OPERATION,
            b
        ));
        assert!(holds(
            "is_top(grass) && top(red_land) == grass && height(grass) == 3",
            &[0, 0, 0, 0],
            OPERATION,
            b
        ));
        assert!(holds(
            "on(grass, wolf) && !on(wolf, grass)",
            &[0, 0, 0, 0],
            OPERATION,
            b
        ));
    }

    fn error(text: &str, scope: Scope) -> ExprError {
        Expr::compile(text, &river(), scope, Ty::Bool).expect_err(text)
    }

    #[test]
    fn rejects_bad_expressions_with_names() {
        assert!(
            matches!(error("at(wolff) == boat", STATE), ExprError::UnknownName { name, .. } if name == "wolff")
        );
        assert!(matches!(error("at(sheep) == 3", STATE), ExprError::Type(_)));
        assert!(matches!(error("count(boat)", STATE), ExprError::Type(_)));
        assert!(matches!(
            error("count(boat) && true", STATE),
            ExprError::Type(_)
        ));
        assert!(matches!(
            error("at(sheep) < at(wolf)", STATE),
            ExprError::Type(_)
        ));
        assert!(matches!(
            error("teleport(sheep)", STATE),
            ExprError::UnknownFunction(..)
        ));
        assert!(matches!(
            error("entity == sheep", STATE),
            ExprError::NeedsOperation(_)
        ));
        assert!(matches!(
            error(
                "count(boat) < 2",
                Scope {
                    reads_state: false,
                    binds_operation: true
                }
            ),
            ExprError::NeedsState(_)
        ));
        assert!(matches!(error("a = 1", STATE), ExprError::Unsupported(_)));
        assert!(matches!(error("(", STATE), ExprError::Parse(_)));
        assert!(matches!(
            error("at(sheep, wolf) == boat", STATE),
            ExprError::Type(_)
        ));
    }

    #[test]
    fn top_of_empty_is_an_evaluation_error_unless_guarded() {
        let v = river();
        let expr = Expr::compile("top(boat) == sheep", &v, STATE, Ty::Bool).expect("compiles");
        let state = StateView {
            position_of: &[0, 0, 0, 0],
            level_of: &[0, 1, 2, 3],
            count: &[4, 0, 0],
            top: &[3, StateView::EMPTY, StateView::EMPTY],
        };
        let env = Env {
            vocabulary: &v,
            state: Some(state),
            bindings: None,
        };
        assert!(matches!(expr.holds(&env), Err(EvalError::EmptyPosition("top", p)) if p == "boat"));
        let guarded = Expr::compile("is_empty(boat) || top(boat) == sheep", &v, STATE, Ty::Bool)
            .expect("compiles");
        assert_eq!(guarded.holds(&env), Ok(true));
    }
}
