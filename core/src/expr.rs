//! Model expressions: plants `f(y, u, k)`, twins, the leader and attack signals.
//!
//! An expression is parsed once into a tree, then compiled into a short postfix
//! program that [`Expr::eval`] runs on a fixed-size stack without allocating.
//!
//! Why not an expression crate: the breakdown rule of DESIGN.md §5 needs every
//! division to see its denominator (`|d| < 1e-9` stops the run with a report
//! naming the model), the assumption monitor and `check` need ∂f/∂u
//! ([`Expr::derivative`]), and results must be bit-identical in every process,
//! so the exact floating-point operations are fixed here: `a^b` is always
//! `f64::powf`, constants are folded with the very operations the evaluator
//! would use, and nothing is reordered.
//!
//! Grammar (usual precedence; `^` binds tighter than unary minus and is
//! right-associative, so `-y^2 = -(y^2)` and `2^3^2 = 2^9`):
//!
//! ```text
//! expr    = term   (('+' | '-') term)*
//! term    = unary  (('*' | '/') unary)*
//! unary   = ('-' | '+') unary | power
//! power   = primary ('^' unary)?
//! primary = number | name | name '(' expr (',' expr)* ')' | '(' expr ')'
//! ```
//!
//! Constants: `pi`, `e`. Functions: `abs sqrt exp ln log10 sin cos tan atan
//! tanh sign` (one argument), `min max` (two), `step(x)` = 1 if x ≥ 0 else 0.

use std::fmt;

/// What went wrong while parsing an expression. Columns count characters from 1.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExprError {
    /// A character that no token starts with.
    #[error("unexpected character `{ch}` at column {col}")]
    BadChar {
        /// The character.
        ch: char,
        /// Where it is.
        col: usize,
    },
    /// A number that does not parse as f64.
    #[error("malformed number `{text}` at column {col}")]
    BadNumber {
        /// The text of the number.
        text: String,
        /// Where it starts.
        col: usize,
    },
    /// The parser needed something else here.
    #[error("expected {expected} at column {col}, found {found}")]
    Unexpected {
        /// What the grammar allows here.
        expected: &'static str,
        /// What is there instead.
        found: String,
        /// Where.
        col: usize,
    },
    /// A name that is neither a variable of this expression nor a constant.
    #[error("unknown variable `{name}` at column {col}; this expression may use {allowed}")]
    UnknownVariable {
        /// The name.
        name: String,
        /// Where.
        col: usize,
        /// The variables this kind of expression may use, for the message.
        allowed: String,
    },
    /// A function name that is not known.
    #[error(
        "unknown function `{name}` at column {col}; known: abs sqrt exp ln log10 sin cos tan atan tanh sign step min max"
    )]
    UnknownFunction {
        /// The name.
        name: String,
        /// Where.
        col: usize,
    },
    /// A known function called with the wrong number of arguments.
    #[error("function `{name}` takes {expected} argument(s), got {got} (column {col})")]
    Arity {
        /// The function.
        name: String,
        /// How many it takes.
        expected: usize,
        /// How many it got.
        got: usize,
        /// Where.
        col: usize,
    },
    /// The expression needs a deeper evaluation stack than [`MAX_DEPTH`].
    #[error("expression is nested too deeply (more than {MAX_DEPTH} levels)")]
    TooDeep,
    /// The expression's tree is deeper than [`MAX_NEST`] (operators inside
    /// operators, a sum of that many terms included).
    #[error("expression is nested more than {MAX_NEST} operators deep (at column {col})")]
    TooNested {
        /// Where the limit was passed.
        col: usize,
    },
    /// Parentheses, calls and exponents nested deeper than [`MAX_PARENS`].
    #[error("parentheses, calls and exponents are nested more than {MAX_PARENS} deep (at column {col})")]
    TooManyParens {
        /// Where the limit was passed.
        col: usize,
    },
    /// The expression has more than [`MAX_NODES`] numbers, names and operators.
    #[error("expression has more than {MAX_NODES} numbers, names and operators")]
    TooLarge,
    /// The expression's derivative (∂/∂`var`, which the paper's estimators
    /// and checks use) needs a deeper evaluation stack than [`MAX_DEPTH`].
    #[error("its derivative ∂/∂{var} is nested too deeply (more than {MAX_DEPTH} levels): simplify the expression")]
    DerivativeTooDeep {
        /// The variable.
        var: &'static str,
    },
    /// Nothing but white space.
    #[error("empty expression")]
    Empty,
}

/// A denominator too close to zero, found while evaluating an expression.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SmallDenominator {
    /// The denominator's value.
    pub value: f64,
}

/// Deepest evaluation stack an expression may need.
pub const MAX_DEPTH: usize = 64;
/// Deepest tree of an expression: every walk over it (folding, compiling,
/// differentiating, dropping) recurses that deep at most, far within any
/// thread's stack; the parser stops there too, so no input overflows it.
pub const MAX_NEST: usize = 256;
/// Deepest nesting of parentheses, calls and exponents (the parser's own
/// recursion: several stack frames a level).
pub const MAX_PARENS: usize = 64;
/// Most numbers, names and operators in an expression.
pub const MAX_NODES: usize = 4096;
/// Stack size of the fast path.
const SMALL_DEPTH: usize = 12;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Func1 {
    Abs,
    Sqrt,
    Exp,
    Ln,
    Log10,
    Sin,
    Cos,
    Tan,
    Atan,
    Tanh,
    Sign,
    Step,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Func2 {
    Min,
    Max,
}

impl Func1 {
    fn by_name(name: &str) -> Option<Self> {
        Some(match name {
            "abs" => Self::Abs,
            "sqrt" => Self::Sqrt,
            "exp" => Self::Exp,
            "ln" => Self::Ln,
            "log10" => Self::Log10,
            "sin" => Self::Sin,
            "cos" => Self::Cos,
            "tan" => Self::Tan,
            "atan" => Self::Atan,
            "tanh" => Self::Tanh,
            "sign" => Self::Sign,
            "step" => Self::Step,
            _ => return None,
        })
    }

    #[cfg(test)]
    fn name(self) -> &'static str {
        match self {
            Self::Abs => "abs",
            Self::Sqrt => "sqrt",
            Self::Exp => "exp",
            Self::Ln => "ln",
            Self::Log10 => "log10",
            Self::Sin => "sin",
            Self::Cos => "cos",
            Self::Tan => "tan",
            Self::Atan => "atan",
            Self::Tanh => "tanh",
            Self::Sign => "sign",
            Self::Step => "step",
        }
    }

    fn apply(self, x: f64) -> f64 {
        match self {
            Self::Abs => x.abs(),
            Self::Sqrt => x.sqrt(),
            Self::Exp => x.exp(),
            Self::Ln => x.ln(),
            Self::Log10 => x.log10(),
            Self::Sin => x.sin(),
            Self::Cos => x.cos(),
            Self::Tan => x.tan(),
            Self::Atan => x.atan(),
            Self::Tanh => x.tanh(),
            // sign(0) = 0, unlike f64::signum.
            Self::Sign => {
                if x > 0.0 {
                    1.0
                } else if x < 0.0 {
                    -1.0
                } else {
                    0.0
                }
            }
            Self::Step => {
                if x >= 0.0 {
                    1.0
                } else {
                    0.0
                }
            }
        }
    }
}

impl Func2 {
    #[cfg(test)]
    fn name(self) -> &'static str {
        match self {
            Self::Min => "min",
            Self::Max => "max",
        }
    }

    fn apply(self, a: f64, b: f64) -> f64 {
        match self {
            Self::Min => a.min(b),
            Self::Max => a.max(b),
        }
    }
}

/// The tree an expression parses into. Variables are indices into the
/// variable list the expression was parsed with.
#[derive(Debug, Clone, PartialEq)]
enum Node {
    Num(f64),
    Var(usize),
    Neg(Box<Node>),
    Add(Box<Node>, Box<Node>),
    Sub(Box<Node>, Box<Node>),
    Mul(Box<Node>, Box<Node>),
    Div(Box<Node>, Box<Node>),
    Pow(Box<Node>, Box<Node>),
    Call1(Func1, Box<Node>),
    Call2(Func2, Box<Node>, Box<Node>),
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Op {
    Num(f64),
    Var(usize),
    Neg,
    Call1(Func1),
    Call2(Func2),
    /// Both operands on the stack.
    Bin(Bin),
    /// Left operand on the stack, right operand a variable.
    BinVar(Bin, usize),
    /// Left operand on the stack, right operand a constant.
    BinNum(Bin, f64),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Bin {
    Add,
    Sub,
    Mul,
    Div,
    Pow,
}

impl Bin {
    /// Whether `a op b` equals `b op a` bit for bit (IEEE `+` and `*` are commutative).
    fn commutes(self) -> bool {
        matches!(self, Self::Add | Self::Mul)
    }

    #[inline(always)]
    fn apply(self, a: f64, b: f64, min_denominator: Option<f64>) -> Result<f64, SmallDenominator> {
        Ok(match self {
            Self::Add => a + b,
            Self::Sub => a - b,
            Self::Mul => a * b,
            Self::Div => {
                if let Some(min) = min_denominator
                    && b.abs() < min
                {
                    return Err(SmallDenominator { value: b });
                }
                a / b
            }
            Self::Pow => a.powf(b),
        })
    }
}

/// Whether `name` is a name an expression can read: a letter or `_`, then
/// letters, digits or `_` (what the lexer reads as one name).
pub fn is_name(name: &str) -> bool {
    let mut chars = name.chars();
    chars.next().is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// Whether `name` is a function or a constant (`pi`, `e`) of expressions.
pub fn is_reserved(name: &str) -> bool {
    Func1::by_name(name).is_some() || matches!(name, "min" | "max" | "pi" | "e")
}

/// A function given from outside the expression language — a Python
/// callable from the Python package — evaluated where an expression would be.
pub type ExternalFn = dyn Fn(&[f64]) -> f64 + Send + Sync;

/// A parsed, compiled expression over a fixed list of variables, or a
/// function given from outside ([`Expr::external`]).
#[derive(Clone)]
pub struct Expr {
    source: String,
    vars: Vec<&'static str>,
    tree: Node,
    program: Vec<Op>,
    depth: usize,
    /// Set for [`Expr::external`]: evaluated instead of `program`.
    external: Option<std::sync::Arc<ExternalFn>>,
}

impl fmt::Debug for Expr {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Expr({:?} in {:?})", self.source, self.vars)
    }
}

impl PartialEq for Expr {
    fn eq(&self, other: &Self) -> bool {
        match (&self.external, &other.external) {
            (None, None) => self.tree == other.tree && self.vars == other.vars,
            (Some(a), Some(b)) => std::sync::Arc::ptr_eq(a, b) && self.vars == other.vars,
            _ => false,
        }
    }
}

impl Expr {
    /// Parses `source`; `vars` are the variable names it may use, in the order
    /// [`Expr::eval`] takes their values.
    ///
    /// ```
    /// use twinlayer_core::expr::Expr;
    ///
    /// let f = Expr::parse("abs(y)*u/(1+abs(y)^2) + 0.2*u", &["y", "u", "k"]).unwrap();
    /// assert_eq!(f.eval(&[1.0, 2.0, 0.0]), 1.0 * 2.0 / 2.0 + 0.2 * 2.0);
    /// // ∂f/∂u at y = 1: 1/2 + 0.2.
    /// assert_eq!(f.derivative("u").eval(&[1.0, 2.0, 0.0]), 0.7);
    /// ```
    pub fn parse(source: &str, vars: &[&'static str]) -> Result<Self, ExprError> {
        Self::parse_with(source, vars, &[])
    }

    /// Like [`Expr::parse`], with named constants: each `(name, value)` is
    /// read as the number `value` wherever `name` appears (a variable of the
    /// same name wins).
    ///
    /// ```
    /// use twinlayer_core::expr::Expr;
    ///
    /// let f = Expr::parse_with("u + kp*err", &["err", "u"], &[("kp".to_owned(), 0.5)]).unwrap();
    /// assert_eq!(f.eval(&[2.0, 1.0]), 2.0);
    /// ```
    pub fn parse_with(source: &str, vars: &[&'static str], constants: &[(String, f64)]) -> Result<Self, ExprError> {
        let tokens = lex(source)?;
        let mut parser = Parser { tokens: &tokens, pos: 0, vars, constants, nest: 0, nodes: 0 };
        let (tree, _) = parser.expr()?;
        if let Some(tok) = parser.peek() {
            return Err(ExprError::Unexpected {
                expected: "an operator or the end",
                found: tok.kind.describe(),
                col: tok.col,
            });
        }
        Self::from_tree(source.to_owned(), vars.to_vec(), fold(tree, false))
    }

    fn from_tree(source: String, vars: Vec<&'static str>, tree: Node) -> Result<Self, ExprError> {
        let mut program = Vec::new();
        compile(&tree, &mut program);
        let depth = stack_depth(&program);
        if depth > MAX_DEPTH {
            return Err(ExprError::TooDeep);
        }
        Ok(Self { source, vars, tree, program, depth, external: None })
    }

    /// A function `f(values)` over `vars` in place of an expression: a
    /// model or a law written in another language (the Python package's
    /// plants, twin models and controllers). `name` is what
    /// [`Expr::source`] says of it (`python:plant.py:plant`); it is no
    /// expression, so a scenario written with it does not load again.
    /// Its value is `f`'s, bit for bit: no denominator is checked (a model's
    /// non-finite value is caught where it is stored, as for expressions).
    /// Its derivative ([`Expr::try_derivative`]) is a central difference.
    pub fn external(name: impl Into<String>, vars: &[&'static str], f: std::sync::Arc<ExternalFn>) -> Self {
        Self {
            source: name.into(),
            vars: vars.to_vec(),
            tree: Node::Num(f64::NAN),
            program: Vec::new(),
            depth: 0,
            external: Some(f),
        }
    }

    /// Whether this is a function given from outside ([`Expr::external`]).
    pub fn is_external(&self) -> bool {
        self.external.is_some()
    }

    /// The text the expression was parsed from.
    pub fn source(&self) -> &str {
        &self.source
    }

    /// Whether the expression reads variable `name`.
    pub fn uses(&self, name: &str) -> bool {
        let Some(index) = self.vars.iter().position(|v| *v == name) else {
            return false;
        };
        if self.external.is_some() {
            // What a function reads is not known: every variable, to be safe.
            return true;
        }
        self.program.iter().any(|op| matches!(*op, Op::Var(i) | Op::BinVar(_, i) if i == index))
    }

    /// Evaluates with `values[i]` for the i-th variable, failing when a
    /// denominator's magnitude is below `min_denominator`.
    ///
    /// # Panics
    /// If `values` is shorter than the variable list.
    #[inline]
    pub fn eval_checked(&self, values: &[f64], min_denominator: f64) -> Result<f64, SmallDenominator> {
        self.run(values, Some(min_denominator))
    }

    /// Evaluates with no denominator check (IEEE semantics: x/0 = ±inf).
    #[inline]
    pub fn eval(&self, values: &[f64]) -> f64 {
        match self.run(values, None) {
            Ok(v) => v,
            Err(_) => unreachable!("no denominator check requested"),
        }
    }

    #[inline]
    fn run(&self, values: &[f64], min_denominator: Option<f64>) -> Result<f64, SmallDenominator> {
        assert!(values.len() >= self.vars.len(), "expression needs {} values", self.vars.len());
        if let Some(f) = &self.external {
            return Ok(f(&values[..self.vars.len()]));
        }
        // Models are shallow: a small stack is cheaper to set up than the largest.
        if self.depth <= SMALL_DEPTH {
            self.run_on(&mut [0.0f64; SMALL_DEPTH], values, min_denominator)
        } else {
            self.run_on(&mut [0.0f64; MAX_DEPTH], values, min_denominator)
        }
    }

    #[inline(always)]
    fn run_on(&self, stack: &mut [f64], values: &[f64], min_denominator: Option<f64>) -> Result<f64, SmallDenominator> {
        let mut top = 0usize;
        for op in &self.program {
            match *op {
                Op::Num(v) => {
                    stack[top] = v;
                    top += 1;
                }
                Op::Var(i) => {
                    stack[top] = values[i];
                    top += 1;
                }
                Op::Neg => stack[top - 1] = -stack[top - 1],
                Op::Call1(f) => stack[top - 1] = f.apply(stack[top - 1]),
                Op::BinVar(b, i) => stack[top - 1] = b.apply(stack[top - 1], values[i], min_denominator)?,
                Op::BinNum(b, v) => stack[top - 1] = b.apply(stack[top - 1], v, min_denominator)?,
                Op::Bin(b) => {
                    top -= 1;
                    stack[top - 1] = b.apply(stack[top - 1], stack[top], min_denominator)?;
                }
                Op::Call2(f) => {
                    top -= 1;
                    stack[top - 1] = f.apply(stack[top - 1], stack[top]);
                }
            }
        }
        debug_assert_eq!(top, 1);
        Ok(stack[0])
    }

    /// The symbolic partial derivative with respect to variable `name`, over
    /// the same variables. `abs`, `sign`, `step`, `min`, `max` are
    /// differentiated piecewise (derivative of `abs(x)` is `sign(x)·x'`).
    /// Validation computes it for every model ([`Expr::try_derivative`]), so
    /// that a model of a loaded scenario always has one.
    ///
    /// # Panics
    /// If `name` is not one of the expression's variables, or the derivative
    /// is too deep to evaluate (which validation refuses).
    pub fn derivative(&self, name: &str) -> Expr {
        self.try_derivative(name).unwrap_or_else(|e| panic!("{:?}: {e}", self.source))
    }

    /// The derivative with respect to `name` ([`Expr::derivative`]), or why
    /// there is none: `name` is not a variable, or the derivative needs a
    /// deeper evaluation stack than [`MAX_DEPTH`].
    pub fn try_derivative(&self, name: &str) -> Result<Expr, ExprError> {
        let Some(var) = self.vars.iter().position(|v| *v == name) else {
            return Err(ExprError::UnknownVariable {
                name: name.to_owned(),
                col: 0,
                allowed: describe_vars(&self.vars),
            });
        };
        let source = format!("d/d{name}[{}]", self.source);
        if let Some(f) = &self.external {
            let f = std::sync::Arc::clone(f);
            return Ok(Self::external(
                source,
                &self.vars,
                std::sync::Arc::new(move |x: &[f64]| central_difference(&*f, x, var)),
            ));
        }
        let tree = fold(derive(&self.tree, var), true);
        Self::from_tree(source, self.vars.clone(), tree)
            .map_err(|_| ExprError::DerivativeTooDeep { var: self.vars[var] })
    }
}

/// ∂f/∂x_var at `x` by a central difference with h = 10⁻⁶·max(1, |x_var|):
/// the derivative of an external function, which has no tree to derive.
fn central_difference(f: &ExternalFn, x: &[f64], var: usize) -> f64 {
    let h = 1e-6 * x[var].abs().max(1.0);
    let mut at = x.to_vec();
    at[var] = x[var] + h;
    let above = f(&at);
    at[var] = x[var] - h;
    let below = f(&at);
    (above - below) / (2.0 * h)
}

// ---------------------------------------------------------------- lexer

#[derive(Debug, Clone, PartialEq)]
enum TokKind {
    Num(f64),
    Name(String),
    Plus,
    Minus,
    Star,
    Slash,
    Caret,
    LParen,
    RParen,
    Comma,
}

impl TokKind {
    fn describe(&self) -> String {
        match self {
            Self::Num(v) => format!("number {v}"),
            Self::Name(n) => format!("`{n}`"),
            Self::Plus => "`+`".into(),
            Self::Minus => "`-`".into(),
            Self::Star => "`*`".into(),
            Self::Slash => "`/`".into(),
            Self::Caret => "`^`".into(),
            Self::LParen => "`(`".into(),
            Self::RParen => "`)`".into(),
            Self::Comma => "`,`".into(),
        }
    }
}

#[derive(Debug, Clone)]
struct Token {
    kind: TokKind,
    col: usize,
}

fn lex(source: &str) -> Result<Vec<Token>, ExprError> {
    let chars: Vec<char> = source.chars().collect();
    let mut tokens = Vec::new();
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        let col = i + 1;
        if c.is_whitespace() {
            i += 1;
            continue;
        }
        let single = match c {
            '+' => Some(TokKind::Plus),
            '-' => Some(TokKind::Minus),
            '*' => Some(TokKind::Star),
            '/' => Some(TokKind::Slash),
            '^' => Some(TokKind::Caret),
            '(' => Some(TokKind::LParen),
            ')' => Some(TokKind::RParen),
            ',' => Some(TokKind::Comma),
            _ => None,
        };
        if let Some(kind) = single {
            tokens.push(Token { kind, col });
            i += 1;
        } else if c.is_ascii_digit() || c == '.' {
            let start = i;
            while i < chars.len() && (chars[i].is_ascii_digit() || chars[i] == '.') {
                i += 1;
            }
            // Exponent: 1e-5, 2.5E3.
            if i < chars.len() && (chars[i] == 'e' || chars[i] == 'E') {
                let mut j = i + 1;
                if j < chars.len() && (chars[j] == '+' || chars[j] == '-') {
                    j += 1;
                }
                if j < chars.len() && chars[j].is_ascii_digit() {
                    i = j;
                    while i < chars.len() && chars[i].is_ascii_digit() {
                        i += 1;
                    }
                }
            }
            let text: String = chars[start..i].iter().collect();
            let value = text.parse::<f64>().map_err(|_| ExprError::BadNumber { text: text.clone(), col })?;
            tokens.push(Token { kind: TokKind::Num(value), col });
        } else if c.is_ascii_alphabetic() || c == '_' {
            let start = i;
            while i < chars.len() && (chars[i].is_ascii_alphanumeric() || chars[i] == '_') {
                i += 1;
            }
            tokens.push(Token { kind: TokKind::Name(chars[start..i].iter().collect()), col });
        } else {
            return Err(ExprError::BadChar { ch: c, col });
        }
    }
    if tokens.is_empty() {
        return Err(ExprError::Empty);
    }
    Ok(tokens)
}

// ---------------------------------------------------------------- parser

struct Parser<'a> {
    tokens: &'a [Token],
    pos: usize,
    vars: &'a [&'static str],
    constants: &'a [(String, f64)],
    /// Levels of the parser's own recursion now.
    nest: usize,
    /// Nodes made so far.
    nodes: usize,
}

impl Parser<'_> {
    fn peek(&self) -> Option<&Token> {
        self.tokens.get(self.pos)
    }

    fn end_col(&self) -> usize {
        self.tokens.last().map_or(1, |t| t.col + 1)
    }

    fn eat(&mut self, kind: &TokKind) -> bool {
        if self.peek().is_some_and(|t| t.kind == *kind) {
            self.pos += 1;
            true
        } else {
            false
        }
    }

    fn expect(&mut self, kind: TokKind, expected: &'static str) -> Result<(), ExprError> {
        if self.eat(&kind) {
            return Ok(());
        }
        Err(self.unexpected(expected))
    }

    fn unexpected(&self, expected: &'static str) -> ExprError {
        match self.peek() {
            Some(tok) => ExprError::Unexpected { expected, found: tok.kind.describe(), col: tok.col },
            None => ExprError::Unexpected { expected, found: "the end".into(), col: self.end_col() },
        }
    }

    /// A node of depth `depth` made: refused past the limits, before it is built on.
    fn made(&mut self, node: Node, depth: usize) -> Result<(Node, usize), ExprError> {
        self.nodes += 1;
        if self.nodes > MAX_NODES {
            return Err(ExprError::TooLarge);
        }
        if depth > MAX_NEST {
            return Err(ExprError::TooNested { col: self.peek().map_or_else(|| self.end_col(), |t| t.col) });
        }
        Ok((node, depth))
    }

    /// Enters one more level of the parser's own recursion (a parenthesis, a
    /// call, an exponent), refused past [`MAX_PARENS`].
    fn enter(&mut self) -> Result<(), ExprError> {
        self.nest += 1;
        if self.nest > MAX_PARENS {
            return Err(ExprError::TooManyParens { col: self.peek().map_or_else(|| self.end_col(), |t| t.col) });
        }
        Ok(())
    }

    fn expr(&mut self) -> Result<(Node, usize), ExprError> {
        let (mut left, mut depth) = self.term()?;
        loop {
            let sub = if self.eat(&TokKind::Plus) {
                false
            } else if self.eat(&TokKind::Minus) {
                true
            } else {
                return Ok((left, depth));
            };
            let (right, d) = self.term()?;
            let (l, r) = (Box::new(left), Box::new(right));
            (left, depth) = self.made(if sub { Node::Sub(l, r) } else { Node::Add(l, r) }, 1 + depth.max(d))?;
        }
    }

    fn term(&mut self) -> Result<(Node, usize), ExprError> {
        let (mut left, mut depth) = self.unary()?;
        loop {
            let div = if self.eat(&TokKind::Star) {
                false
            } else if self.eat(&TokKind::Slash) {
                true
            } else {
                return Ok((left, depth));
            };
            let (right, d) = self.unary()?;
            let (l, r) = (Box::new(left), Box::new(right));
            (left, depth) = self.made(if div { Node::Div(l, r) } else { Node::Mul(l, r) }, 1 + depth.max(d))?;
        }
    }

    fn unary(&mut self) -> Result<(Node, usize), ExprError> {
        // Signs in a row are counted as one level each, iteratively.
        let mut negate = Vec::new();
        loop {
            if self.eat(&TokKind::Minus) {
                negate.push(true);
            } else if self.eat(&TokKind::Plus) {
                negate.push(false);
            } else {
                break;
            }
            if negate.len() > MAX_NEST {
                return Err(ExprError::TooNested { col: self.peek().map_or_else(|| self.end_col(), |t| t.col) });
            }
        }
        let (mut node, mut depth) = self.power()?;
        for minus in negate.into_iter().rev() {
            if minus {
                (node, depth) = self.made(Node::Neg(Box::new(node)), depth + 1)?;
            }
        }
        Ok((node, depth))
    }

    fn power(&mut self) -> Result<(Node, usize), ExprError> {
        let (base, depth) = self.primary()?;
        if self.eat(&TokKind::Caret) {
            self.enter()?;
            let (exponent, d) = self.unary()?;
            self.nest -= 1;
            return self.made(Node::Pow(Box::new(base), Box::new(exponent)), 1 + depth.max(d));
        }
        Ok((base, depth))
    }

    fn primary(&mut self) -> Result<(Node, usize), ExprError> {
        let Some(tok) = self.peek().cloned() else {
            return Err(self.unexpected("a number, a name or `(`"));
        };
        self.pos += 1;
        match tok.kind {
            TokKind::Num(v) => self.made(Node::Num(v), 1),
            TokKind::LParen => {
                self.enter()?;
                let inner = self.expr()?;
                self.nest -= 1;
                self.expect(TokKind::RParen, "`)`")?;
                Ok(inner)
            }
            TokKind::Name(name) if self.peek().is_some_and(|t| t.kind == TokKind::LParen) => {
                self.pos += 1;
                self.enter()?;
                let mut args = vec![self.expr()?];
                while self.eat(&TokKind::Comma) {
                    args.push(self.expr()?);
                }
                self.nest -= 1;
                self.expect(TokKind::RParen, "`,` or `)`")?;
                let depth = 1 + args.iter().map(|(_, d)| *d).max().unwrap_or(0);
                let node = call(&name, args.into_iter().map(|(n, _)| n).collect(), tok.col)?;
                self.made(node, depth)
            }
            TokKind::Name(name) => {
                if let Some(i) = self.vars.iter().position(|v| *v == name) {
                    return self.made(Node::Var(i), 1);
                }
                if let Some((_, v)) = self.constants.iter().find(|(c, _)| *c == name) {
                    return self.made(Node::Num(*v), 1);
                }
                match name.as_str() {
                    "pi" => self.made(Node::Num(std::f64::consts::PI), 1),
                    "e" => self.made(Node::Num(std::f64::consts::E), 1),
                    _ => Err(ExprError::UnknownVariable { name, col: tok.col, allowed: describe_vars(self.vars) }),
                }
            }
            other => {
                self.pos -= 1;
                let _ = other;
                Err(self.unexpected("a number, a name or `(`"))
            }
        }
    }
}

fn describe_vars(vars: &[&str]) -> String {
    match vars {
        [] => "no variables".into(),
        [one] => format!("only `{one}`"),
        _ => {
            let names: Vec<String> = vars.iter().map(|v| format!("`{v}`")).collect();
            names.join(", ")
        }
    }
}

fn call(name: &str, mut args: Vec<Node>, col: usize) -> Result<Node, ExprError> {
    let arity = |expected: usize, got: usize| ExprError::Arity { name: name.to_owned(), expected, got, col };
    if let Some(f) = Func1::by_name(name) {
        if args.len() != 1 {
            return Err(arity(1, args.len()));
        }
        return Ok(Node::Call1(f, Box::new(args.remove(0))));
    }
    let f = match name {
        "min" => Func2::Min,
        "max" => Func2::Max,
        _ => {
            return Err(ExprError::UnknownFunction { name: name.to_owned(), col });
        }
    };
    if args.len() != 2 {
        return Err(arity(2, args.len()));
    }
    let b = args.pop().expect("two arguments");
    let a = args.pop().expect("two arguments");
    Ok(Node::Call2(f, Box::new(a), Box::new(b)))
}

// ---------------------------------------------------------------- folding, compiling

/// Folds constant subtrees with the same operations the evaluator uses. With
/// `identities`, also removes what a derivative produces (`x*0`, `x*1`, `x+0`,
/// …): those rewrites can change a signed zero or `0*inf`, so they are applied
/// to derivatives only, never to a model the user wrote.
fn fold(node: Node, identities: bool) -> Node {
    use Node::*;
    let num = |n: &Node| if let Num(v) = n { Some(*v) } else { None };
    match node {
        Num(_) | Var(_) => node,
        Neg(a) => match fold(*a, identities) {
            Num(v) => Num(-v),
            a => Neg(Box::new(a)),
        },
        Call1(f, a) => match fold(*a, identities) {
            Num(v) => Num(f.apply(v)),
            a => Call1(f, Box::new(a)),
        },
        Call2(f, a, b) => match (fold(*a, identities), fold(*b, identities)) {
            (Num(x), Num(y)) => Num(f.apply(x, y)),
            (a, b) => Call2(f, Box::new(a), Box::new(b)),
        },
        Add(a, b) => {
            let (a, b) = (fold(*a, identities), fold(*b, identities));
            match (num(&a), num(&b)) {
                (Some(x), Some(y)) => Num(x + y),
                (Some(x), None) if identities && x == 0.0 => b,
                (None, Some(y)) if identities && y == 0.0 => a,
                _ => Add(Box::new(a), Box::new(b)),
            }
        }
        Sub(a, b) => {
            let (a, b) = (fold(*a, identities), fold(*b, identities));
            match (num(&a), num(&b)) {
                (Some(x), Some(y)) => Num(x - y),
                (Some(x), None) if identities && x == 0.0 => Neg(Box::new(b)),
                (None, Some(y)) if identities && y == 0.0 => a,
                _ => Sub(Box::new(a), Box::new(b)),
            }
        }
        Mul(a, b) => {
            let (a, b) = (fold(*a, identities), fold(*b, identities));
            match (num(&a), num(&b)) {
                (Some(x), Some(y)) => Num(x * y),
                (Some(x), None) | (None, Some(x)) if identities && x == 0.0 => Num(0.0),
                (Some(x), None) if identities && x == 1.0 => b,
                (None, Some(y)) if identities && y == 1.0 => a,
                _ => Mul(Box::new(a), Box::new(b)),
            }
        }
        Div(a, b) => {
            let (a, b) = (fold(*a, identities), fold(*b, identities));
            match (num(&a), num(&b)) {
                // A constant division by zero is left to the evaluator, so that
                // the denominator check reports it.
                (Some(x), Some(y)) if y != 0.0 => Num(x / y),
                (Some(x), None) if identities && x == 0.0 => Num(0.0),
                (None, Some(y)) if identities && y == 1.0 => a,
                _ => Div(Box::new(a), Box::new(b)),
            }
        }
        Pow(a, b) => {
            let (a, b) = (fold(*a, identities), fold(*b, identities));
            match (num(&a), num(&b)) {
                (Some(x), Some(y)) => Num(x.powf(y)),
                (None, Some(y)) if identities && y == 1.0 => a,
                (None, Some(y)) if identities && y == 0.0 => Num(1.0),
                _ => Pow(Box::new(a), Box::new(b)),
            }
        }
    }
}

/// Postfix code for `node`. A binary operation whose right operand is a
/// variable or a constant takes it as an immediate (`BinVar`, `BinNum`); for
/// `+` and `*` a left immediate is swapped to the right, which IEEE
/// commutativity makes exact. Fewer instructions, same bits.
fn compile(node: &Node, out: &mut Vec<Op>) {
    let immediate = |bin: Bin, n: &Node| match n {
        Node::Var(i) => Some(Op::BinVar(bin, *i)),
        Node::Num(v) => Some(Op::BinNum(bin, *v)),
        _ => None,
    };
    match node {
        Node::Num(v) => out.push(Op::Num(*v)),
        Node::Var(i) => out.push(Op::Var(*i)),
        Node::Neg(a) => {
            compile(a, out);
            out.push(Op::Neg);
        }
        Node::Call1(f, a) => {
            compile(a, out);
            out.push(Op::Call1(*f));
        }
        Node::Add(a, b) | Node::Sub(a, b) | Node::Mul(a, b) | Node::Div(a, b) | Node::Pow(a, b) => {
            let bin = match node {
                Node::Add(..) => Bin::Add,
                Node::Sub(..) => Bin::Sub,
                Node::Mul(..) => Bin::Mul,
                Node::Div(..) => Bin::Div,
                _ => Bin::Pow,
            };
            if let Some(op) = immediate(bin, b) {
                compile(a, out);
                out.push(op);
            } else if let Some(op) = immediate(bin, a).filter(|_| bin.commutes()) {
                compile(b, out);
                out.push(op);
            } else {
                compile(a, out);
                compile(b, out);
                out.push(Op::Bin(bin));
            }
        }
        Node::Call2(f, a, b) => {
            compile(a, out);
            compile(b, out);
            out.push(Op::Call2(*f));
        }
    }
}

fn stack_depth(program: &[Op]) -> usize {
    let (mut depth, mut max) = (0usize, 0usize);
    for op in program {
        match op {
            Op::Num(_) | Op::Var(_) => depth += 1,
            Op::Neg | Op::Call1(_) | Op::BinVar(..) | Op::BinNum(..) => {}
            Op::Bin(_) | Op::Call2(_) => depth -= 1,
        }
        max = max.max(depth);
    }
    max
}

// ---------------------------------------------------------------- derivative

fn derive(node: &Node, var: usize) -> Node {
    use Node::*;
    let b = |n: Node| Box::new(n);
    match node {
        Num(_) => Num(0.0),
        Var(i) => Num(if *i == var { 1.0 } else { 0.0 }),
        Neg(a) => Neg(b(derive(a, var))),
        Add(x, y) => Add(b(derive(x, var)), b(derive(y, var))),
        Sub(x, y) => Sub(b(derive(x, var)), b(derive(y, var))),
        Mul(x, y) => Add(b(Mul(b(derive(x, var)), y.clone())), b(Mul(x.clone(), b(derive(y, var))))),
        Div(x, y) => {
            let dy = fold(derive(y, var), true);
            if dy == Num(0.0) {
                // A denominator free of the variable: (x/y)' = x'/y.
                Div(b(derive(x, var)), y.clone())
            } else {
                Div(
                    b(Sub(b(Mul(b(derive(x, var)), y.clone())), b(Mul(x.clone(), b(dy))))),
                    b(Mul(y.clone(), y.clone())),
                )
            }
        }
        Pow(x, y) => {
            let dy = fold(derive(y, var), true);
            if dy == Num(0.0) {
                // d(x^c) = c·x^(c-1)·x'
                Mul(b(Mul(y.clone(), b(Pow(x.clone(), b(Sub(y.clone(), b(Num(1.0)))))))), b(derive(x, var)))
            } else {
                // d(x^y) = x^y·(y'·ln x + y·x'/x)
                Mul(
                    b(node.clone()),
                    b(Add(
                        b(Mul(b(dy), b(Call1(Func1::Ln, x.clone())))),
                        b(Div(b(Mul(y.clone(), b(derive(x, var)))), x.clone())),
                    )),
                )
            }
        }
        Call1(f, x) => {
            let dx = b(derive(x, var));
            let outer = match f {
                Func1::Abs => Call1(Func1::Sign, x.clone()),
                Func1::Sqrt => Div(b(Num(0.5)), b(node.clone())),
                Func1::Exp => node.clone(),
                Func1::Ln => Div(b(Num(1.0)), x.clone()),
                Func1::Log10 => Div(b(Num(std::f64::consts::LOG10_E)), x.clone()),
                Func1::Sin => Call1(Func1::Cos, x.clone()),
                Func1::Cos => Neg(b(Call1(Func1::Sin, x.clone()))),
                Func1::Tan => {
                    Div(b(Num(1.0)), b(Mul(b(Call1(Func1::Cos, x.clone())), b(Call1(Func1::Cos, x.clone())))))
                }
                Func1::Atan => Div(b(Num(1.0)), b(Add(b(Num(1.0)), b(Mul(x.clone(), x.clone()))))),
                Func1::Tanh => Sub(b(Num(1.0)), b(Mul(b(node.clone()), b(node.clone())))),
                Func1::Sign | Func1::Step => Num(0.0),
            };
            Mul(b(outer), dx)
        }
        Call2(f, x, y) => {
            // Piecewise: the derivative of the branch that is selected.
            // min(x,y)' = step(y-x)·x' + (1-step(y-x))·y'  (ties pick x).
            let sel = Call1(Func1::Step, b(Sub(y.clone(), x.clone())));
            let sel = match f {
                Func2::Min => sel,
                Func2::Max => Sub(b(Num(1.0)), b(sel)),
            };
            Add(b(Mul(b(sel.clone()), b(derive(x, var)))), b(Mul(b(Sub(b(Num(1.0)), b(sel))), b(derive(y, var)))))
        }
    }
}

impl fmt::Display for Expr {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.source)
    }
}

/// The tree as text, for test messages.
#[cfg(test)]
fn unparse(node: &Node, vars: &[&str]) -> String {
    match node {
        Node::Num(v) => format!("{v}"),
        Node::Var(i) => vars[*i].to_owned(),
        Node::Neg(a) => format!("(-{})", unparse(a, vars)),
        Node::Add(a, b) => format!("({} + {})", unparse(a, vars), unparse(b, vars)),
        Node::Sub(a, b) => format!("({} - {})", unparse(a, vars), unparse(b, vars)),
        Node::Mul(a, b) => format!("({} * {})", unparse(a, vars), unparse(b, vars)),
        Node::Div(a, b) => format!("({} / {})", unparse(a, vars), unparse(b, vars)),
        Node::Pow(a, b) => format!("({} ^ {})", unparse(a, vars), unparse(b, vars)),
        Node::Call1(f, a) => format!("{}({})", f.name(), unparse(a, vars)),
        Node::Call2(f, a, b) => format!("{}({}, {})", f.name(), unparse(a, vars), unparse(b, vars)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const YUK: &[&str] = &["y", "u", "k"];

    fn ev(src: &str, y: f64, u: f64, k: f64) -> f64 {
        Expr::parse(src, YUK).unwrap().eval(&[y, u, k])
    }

    /// Guards an external function: its values are the function's, it
    /// equals only itself, and its derivative is the central difference
    /// (exact for a function linear in the variable, up to rounding).
    #[test]
    fn an_external_function_is_evaluated_as_given() {
        let f: std::sync::Arc<ExternalFn> = std::sync::Arc::new(|x: &[f64]| x[0] * 0.5 + x[1] * x[1]);
        let e = Expr::external("python:f", YUK, f.clone());
        assert_eq!(e.eval(&[1.0, 3.0, 7.0]), 9.5);
        assert_eq!(e.eval_checked(&[1.0, 3.0, 7.0], 1e300), Ok(9.5));
        assert_eq!(e.source(), "python:f");
        assert!(e.is_external() && e.uses("k"));
        assert_eq!(e, e.clone());
        assert_eq!(e, Expr::external("python:f", YUK, f.clone()), "the same function");
        let g: std::sync::Arc<ExternalFn> = std::sync::Arc::new(move |x: &[f64]| f(x));
        assert_ne!(e, Expr::external("python:f", YUK, g), "another function");
        assert_ne!(e, Expr::parse("y*0.5 + u*u", YUK).unwrap());
        let d = e.try_derivative("y").unwrap();
        assert!((d.eval(&[1.0, 3.0, 7.0]) - 0.5).abs() < 1e-9);
        let du = e.try_derivative("u").unwrap();
        assert!((du.eval(&[1.0, 3.0, 7.0]) - 6.0).abs() < 1e-6);
        assert!(e.try_derivative("z").is_err());
    }

    /// Guards operator precedence and associativity as documented in the module.
    #[test]
    fn precedence_and_associativity() {
        assert_eq!(ev("1 + 2 * 3", 0.0, 0.0, 0.0), 7.0);
        assert_eq!(ev("-y^2", 3.0, 0.0, 0.0), -9.0);
        assert_eq!(ev("2^3^2", 0.0, 0.0, 0.0), 512.0);
        assert_eq!(ev("8 / 4 / 2", 0.0, 0.0, 0.0), 1.0);
        assert_eq!(ev("1 - 2 - 3", 0.0, 0.0, 0.0), -4.0);
        assert_eq!(ev("2^-1", 0.0, 0.0, 0.0), 0.5);
        assert_eq!(ev("(1 + 2) * 3", 0.0, 0.0, 0.0), 9.0);
        assert_eq!(ev("1e-2 * k", 0.0, 0.0, 5.0), 0.05);
    }

    /// Guards that the paper's plant evaluates exactly as the hand-written formula.
    #[test]
    fn paper_plant_matches_formula() {
        let (y, u) = (0.7_f64, -1.3_f64);
        let got = ev("abs(y)*u/(1+abs(y)^2) + 0.2*u", y, u, 0.0);
        let want = y.abs() * u / (1.0 + y.abs().powf(2.0)) + 0.2 * u;
        assert_eq!(got.to_bits(), want.to_bits());
    }

    /// Guards the functions and constants a user is promised.
    #[test]
    fn functions_and_constants() {
        assert_eq!(ev("sin(pi*k/100)", 0.0, 0.0, 50.0), (std::f64::consts::PI * 50.0 / 100.0).sin());
        assert_eq!(ev("sqrt(4) + abs(-2) + exp(0) + ln(e)", 0.0, 0.0, 0.0), 6.0);
        assert_eq!(ev("min(y, u) + max(y, u)", 1.0, 5.0, 0.0), 6.0);
        assert_eq!(ev("sign(y) + step(u)", -3.0, 0.0, 0.0), 0.0);
        assert_eq!(ev("sign(0)", 0.0, 0.0, 0.0), 0.0);
    }

    /// Guards the error messages users see for malformed expressions.
    #[test]
    fn parse_errors_name_the_column() {
        let err = Expr::parse("y + x", YUK).unwrap_err();
        assert_eq!(err.to_string(), "unknown variable `x` at column 5; this expression may use `y`, `u`, `k`");
        let err = Expr::parse("k*y", &["k"]).unwrap_err();
        assert!(err.to_string().contains("only `k`"), "{err}");
        let err = Expr::parse("sin(y", YUK).unwrap_err();
        assert_eq!(err.to_string(), "expected `,` or `)` at column 6, found the end");
        let err = Expr::parse("2 * * y", YUK).unwrap_err();
        assert_eq!(err.to_string(), "expected a number, a name or `(` at column 5, found `*`");
        let err = Expr::parse("foo(y)", YUK).unwrap_err();
        assert!(matches!(err, ExprError::UnknownFunction { col: 1, .. }), "{err}");
        let err = Expr::parse("min(y)", YUK).unwrap_err();
        assert_eq!(err.to_string(), "function `min` takes 2 argument(s), got 1 (column 1)");
        assert_eq!(Expr::parse("  ", YUK).unwrap_err(), ExprError::Empty);
        assert!(matches!(Expr::parse("y $ 2", YUK).unwrap_err(), ExprError::BadChar { ch: '$', col: 3 }));
        assert!(matches!(Expr::parse("1..2", YUK).unwrap_err(), ExprError::BadNumber { .. }));
        assert!(matches!(Expr::parse("y 2", YUK).unwrap_err(), ExprError::Unexpected { col: 3, .. }));
        // As deep as the parentheses' limit allows: its stack fits.
        let deep = format!("{}y{}", "(y-".repeat(MAX_PARENS), ")".repeat(MAX_PARENS));
        assert!(Expr::parse(&deep, YUK).is_ok());
        let deeper = format!("{}y{}", "(sin(y)+".repeat(80), ")".repeat(80));
        assert!(matches!(Expr::parse(&deeper, YUK).unwrap_err(), ExprError::TooManyParens { .. }));
    }

    /// Guards the parser against input that once overflowed the stack or
    /// panicked: 10 000 nested signs, calls and parentheses, and a flat sum
    /// of 7 000 terms are refused with an error (no recursion reaches them),
    /// as is a model whose derivative is too deep to evaluate; the largest
    /// allowed sizes still parse.
    #[test]
    fn no_input_overflows_the_parser() {
        for deep in [
            "-".repeat(10_000) + "u",
            "sin(".repeat(10_000) + "u" + &")".repeat(10_000),
            "(".repeat(1_000_000) + "u",
            "u^".repeat(10_000) + "u",
            vec!["u"; 7_000].join("+"),
            vec!["u"; 5_000].join("*"),
        ] {
            let err = Expr::parse(&deep, YUK).unwrap_err();
            assert!(
                matches!(
                    err,
                    ExprError::TooNested { .. }
                        | ExprError::TooManyParens { .. }
                        | ExprError::TooLarge
                        | ExprError::TooDeep
                ),
                "{}…: {err}",
                &deep[..20]
            );
        }
        assert!(Expr::parse(&vec!["u"; MAX_NEST].join("+"), YUK).is_ok(), "a sum of MAX_NEST terms parses");
        let nested = (0..30).fold("y".to_owned(), |acc, i| format!("max(u, min(y + {i}, {acc}))"));
        let e = Expr::parse(&nested, YUK).unwrap();
        assert!(matches!(e.try_derivative("u"), Err(ExprError::DerivativeTooDeep { var: "u" })));
        assert!(matches!(e.try_derivative("q"), Err(ExprError::UnknownVariable { .. })));
    }

    /// Guards the denominator check that turns a vanishing model denominator into a breakdown.
    #[test]
    fn small_denominator_is_reported() {
        let e = Expr::parse("u/(1+y^3)", YUK).unwrap();
        let err = e.eval_checked(&[-1.0, 1.0, 0.0], 1e-9).unwrap_err();
        assert_eq!(err.value, 0.0);
        assert!(e.eval_checked(&[0.0, 1.0, 0.0], 1e-9).is_ok());
        // A constant zero denominator is not folded away, so it is reported too.
        let z = Expr::parse("1/0 + y", YUK).unwrap();
        assert!(z.eval_checked(&[0.0, 0.0, 0.0], 1e-9).is_err());
    }

    /// Guards symbolic derivatives against central differences.
    #[test]
    fn derivative_matches_finite_difference() {
        let sources = [
            "abs(y)*u/(1+abs(y)^2) + 0.2*u",
            "abs(y)*u/(2+y^3) + 0.5*u",
            "sin(u)*exp(y) + sqrt(u^2+1) - tanh(u*y)",
            "u^y + ln(u) + atan(u) + tan(u/3) + log10(u)",
            "min(u, 2*u) + max(u^2, y)",
            "-u/y + cos(u)",
        ];
        for src in sources {
            let e = Expr::parse(src, YUK).unwrap();
            let d = e.derivative("u");
            for (y, u) in [(0.3, 1.1), (1.7, 0.4), (0.9, 2.5)] {
                let h = 1e-6;
                let fd = (e.eval(&[y, u + h, 0.0]) - e.eval(&[y, u - h, 0.0])) / (2.0 * h);
                let got = d.eval(&[y, u, 0.0]);
                assert!((fd - got).abs() < 1e-6 * (1.0 + fd.abs()), "{src} at ({y},{u}): {got} vs {fd}");
            }
        }
    }

    /// Guards that derivatives of expressions affine in u simplify to u-free ones.
    #[test]
    fn derivative_simplifies() {
        let e = Expr::parse("abs(y)*u/(1+abs(y)^2) + 0.2*u", YUK).unwrap();
        let d = e.derivative("u");
        assert!(!d.uses("u"), "{}", unparse(&d.tree, YUK));
        assert!(d.uses("y"));
        assert!(!Expr::parse("3*k", YUK).unwrap().derivative("u").uses("k"));
    }

    /// Guards `uses`, which validation relies on to know what an expression reads.
    #[test]
    fn uses_reports_variables_read() {
        let e = Expr::parse("y + 0*u", YUK).unwrap();
        assert!(e.uses("y"));
        assert!(e.uses("u"), "a user's model is never simplified");
        assert!(!e.uses("nope"));
    }
}
