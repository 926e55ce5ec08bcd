//! The safety specification's language: LTL over the environment's labels (section III.A,
//! `eq:safetyspecification`).
//!
//! Text -> [`Spec`]: a recursive-descent parser (errors carry the column of the problem), then
//! negation normal form ([`Nnf`]), where membership in the *safety fragment* is syntactic: after
//! pushing negations to the propositions only `X`, `G`, `W` (weak until) and `R` (release) may
//! remain; `F` and `U` in positive position demand that something eventually happens, which no
//! finite prefix can refute, so they are rejected with their position.
//!
//! Finite-prefix semantics (what the monitor decides after each step, and what
//! [`holds_on_prefix`] evaluates directly): a prefix violates the formula iff its positions alone
//! refute it. Obligations that fall beyond the prefix are pending and count as satisfied, except
//! the constant `false`, which no continuation can satisfy. `X φ` on the last position of a
//! finished episode is therefore satisfied (a weak next), so `G(traction -> X !braking)` does not
//! fail just because the run stopped after a traction step.

use std::fmt;

/// Atomic propositions the label function provides for each step (one bit each in [`Labels`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Prop {
    /// The step's operating mode (action > coast band).
    Traction,
    Coasting,
    Braking,
    /// Speed at or below the static limit everywhere on the step (and at rest at the stopping
    /// point on the last step).
    WithinLimit,
    /// The negation of `within_limit`.
    Overspeed,
    /// Speed at the end of the step at or above the speed floor (the paper's `speed > 1` km/h).
    AboveFloor,
    /// At rest at the end of the step (only the stopping point).
    Stopped,
    /// Moving at or below the creep speed at the end of the step ([`crate::sim::env::EnvConfig`]'s
    /// `creep_speed_kmh`): the train is nearly at rest between stations.
    Creep,
}

impl Prop {
    pub const ALL: [Prop; 8] = [
        Prop::Traction,
        Prop::Coasting,
        Prop::Braking,
        Prop::WithinLimit,
        Prop::Overspeed,
        Prop::AboveFloor,
        Prop::Stopped,
        Prop::Creep,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Prop::Traction => "traction",
            Prop::Coasting => "coasting",
            Prop::Braking => "braking",
            Prop::WithinLimit => "within_limit",
            Prop::Overspeed => "overspeed",
            Prop::AboveFloor => "above_floor",
            Prop::Stopped => "stopped",
            Prop::Creep => "creep",
        }
    }

    pub fn from_name(name: &str) -> Option<Prop> {
        Prop::ALL.into_iter().find(|p| p.name() == name)
    }

    #[inline]
    pub fn bit(self) -> u8 {
        1 << (self as u8)
    }
}

/// Number of distinct label sets (letters of the monitor's alphabet).
pub const N_LETTERS: usize = 1 << Prop::ALL.len();

/// The set of propositions that hold on one step: one letter of the trace.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Labels(pub u8);

impl Labels {
    #[inline]
    pub fn with(self, p: Prop) -> Labels {
        Labels(self.0 | p.bit())
    }

    #[inline]
    pub fn contains(self, p: Prop) -> bool {
        self.0 & p.bit() != 0
    }

    pub fn props(self) -> impl Iterator<Item = Prop> {
        Prop::ALL.into_iter().filter(move |p| self.contains(*p))
    }
}

impl fmt::Display for Labels {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let names: Vec<&str> = self.props().map(Prop::name).collect();
        write!(f, "{{{}}}", names.join(", "))
    }
}

/// The paper's `eq:safetyspecification`, in the safety fragment. Clauses 1-2: the speed floor
/// (scoped by `stopped`: the train is at rest only at the stopping point, where the floor cannot
/// hold) and the limit everywhere (which includes stopping at the stopping point, whose limit is
/// 0). Clauses 3-4: no direct switch between traction and braking. The paper prints them as
/// `G(acceleration -> X(coasting) U braking)`, which is not a safety property (the strong until
/// demands braking eventually) and not the stated intent ("cannot directly change from
/// acceleration to braking"); `G(traction -> X !braking)` says exactly that. The mandatory
/// coasting step stands for the drive's changeover interval; a changeover from a step that ends
/// at creep speed (`creep`, nearly at rest) is exempt: there one 40 m coasting step would last up
/// to `dx / floor` (145 s at 1 km/h) instead of the 1-3 s it lasts at line speed, and a direct
/// changeover is what every departure does (see [`crate::sim::env`], "Low speeds").
pub const DEFAULT_SPEC: &str = "G(above_floor | stopped) & G(within_limit) \
     & G(traction & !creep -> X !braking) & G(braking & !creep -> X !traction)";

/// The paper's switching clauses without the creep exemption (`[shield] spec` in a pipeline).
pub const STRICT_SWITCHING_SPEC: &str = "G(above_floor | stopped) & G(within_limit) \
     & G(traction -> X !braking) & G(braking -> X !traction)";

/// A bad specification: the problem and the (1-based) column where it is.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("safety spec, column {column}: {problem}\n  {text}\n  {caret}")]
pub struct LtlError {
    pub column: usize,
    pub problem: String,
    pub text: String,
    pub caret: String,
}

impl LtlError {
    fn at(text: &str, byte: usize, problem: String) -> LtlError {
        let column = text[..byte.min(text.len())].chars().count() + 1;
        LtlError {
            column,
            problem,
            text: text.to_string(),
            caret: format!("{}^", " ".repeat(column - 1)),
        }
    }
}

/// A parsed formula node with the byte offset of its operator or proposition.
#[derive(Debug, Clone, PartialEq)]
pub struct Ltl {
    pub kind: LtlKind,
    pub pos: usize,
    /// Byte range of the whole subformula in the text.
    pub span: (usize, usize),
}

#[derive(Debug, Clone, PartialEq)]
pub enum LtlKind {
    True,
    False,
    Prop(Prop),
    Not(Box<Ltl>),
    And(Box<Ltl>, Box<Ltl>),
    Or(Box<Ltl>, Box<Ltl>),
    Implies(Box<Ltl>, Box<Ltl>),
    Next(Box<Ltl>),
    Globally(Box<Ltl>),
    Finally(Box<Ltl>),
    Until(Box<Ltl>, Box<Ltl>),
    WeakUntil(Box<Ltl>, Box<Ltl>),
    Release(Box<Ltl>, Box<Ltl>),
}

/// A formula in negation normal form, canonical: `And`/`Or` are flattened, sorted, deduplicated
/// and constant-folded (only through `&` and `|`: that is what keeps [`holds_on_prefix`] and the
/// progression monitor in exact agreement), so structurally equal formulas are equal values.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Nnf {
    False,
    True,
    Lit(Prop, bool),
    And(Vec<Nnf>),
    Or(Vec<Nnf>),
    Next(Box<Nnf>),
    Globally(Box<Nnf>),
    WeakUntil(Box<Nnf>, Box<Nnf>),
    Release(Box<Nnf>, Box<Nnf>),
}

impl Nnf {
    /// Canonical conjunction.
    pub fn and(parts: Vec<Nnf>) -> Nnf {
        let mut flat = Vec::with_capacity(parts.len());
        for p in parts {
            match p {
                Nnf::False => return Nnf::False,
                Nnf::True => {}
                Nnf::And(inner) => flat.extend(inner),
                other => flat.push(other),
            }
        }
        flat.sort();
        flat.dedup();
        match flat.len() {
            0 => Nnf::True,
            1 => flat.pop().expect("one element"),
            _ => Nnf::And(flat),
        }
    }

    /// Canonical disjunction.
    pub fn or(parts: Vec<Nnf>) -> Nnf {
        let mut flat = Vec::with_capacity(parts.len());
        for p in parts {
            match p {
                Nnf::True => return Nnf::True,
                Nnf::False => {}
                Nnf::Or(inner) => flat.extend(inner),
                other => flat.push(other),
            }
        }
        flat.sort();
        flat.dedup();
        match flat.len() {
            0 => Nnf::False,
            1 => flat.pop().expect("one element"),
            _ => Nnf::Or(flat),
        }
    }

    /// Whether a proposition occurs in the formula.
    pub fn mentions(&self, p: Prop) -> bool {
        match self {
            Nnf::False | Nnf::True => false,
            Nnf::Lit(q, _) => *q == p,
            Nnf::And(v) | Nnf::Or(v) => v.iter().any(|f| f.mentions(p)),
            Nnf::Next(f) | Nnf::Globally(f) => f.mentions(p),
            Nnf::WeakUntil(a, b) | Nnf::Release(a, b) => a.mentions(p) || b.mentions(p),
        }
    }
}

/// One top-level conjunct of the specification: its text (for intervention records) and formula.
#[derive(Debug, Clone, PartialEq)]
pub struct Clause {
    pub text: String,
    pub formula: Nnf,
}

/// A parsed, checked safety specification: the conjunction of its clauses.
#[derive(Debug, Clone, PartialEq)]
pub struct Spec {
    text: String,
    clauses: Vec<Clause>,
}

impl Spec {
    /// Parses `text` and checks it lies in the safety fragment.
    pub fn parse(text: &str) -> Result<Spec, LtlError> {
        let tokens = lex(text)?;
        let mut parser = Parser {
            text,
            tokens,
            at: 0,
        };
        let formula = parser.implication()?;
        if let Some(tok) = parser.peek() {
            return Err(LtlError::at(
                text,
                tok.pos,
                format!("unexpected `{}` after a complete formula", tok.kind),
            ));
        }
        let mut parts = Vec::new();
        top_level_conjuncts(&formula, &mut parts);
        let clauses = parts
            .into_iter()
            .map(|f| {
                Ok(Clause {
                    text: text[f.span.0..f.span.1].trim().to_string(),
                    formula: to_nnf(text, f, true)?,
                })
            })
            .collect::<Result<Vec<_>, LtlError>>()?;
        Ok(Spec {
            text: text.to_string(),
            clauses,
        })
    }

    pub fn text(&self) -> &str {
        &self.text
    }

    pub fn clauses(&self) -> &[Clause] {
        &self.clauses
    }

    /// The whole specification as one formula.
    pub fn formula(&self) -> Nnf {
        Nnf::and(self.clauses.iter().map(|c| c.formula.clone()).collect())
    }
}

impl Default for Spec {
    fn default() -> Self {
        Spec::parse(DEFAULT_SPEC).expect("the default spec parses")
    }
}

fn top_level_conjuncts<'a>(f: &'a Ltl, out: &mut Vec<&'a Ltl>) {
    match &f.kind {
        LtlKind::And(a, b) => {
            top_level_conjuncts(a, out);
            top_level_conjuncts(b, out);
        }
        _ => out.push(f),
    }
}

/// Negation normal form under `positive` polarity; `F` and `U` in positive position (and
/// negated `G`, `W`, `R`, which become them) leave the safety fragment.
fn to_nnf(text: &str, f: &Ltl, positive: bool) -> Result<Nnf, LtlError> {
    let outside = |what: &str| {
        Err(LtlError::at(
            text,
            f.pos,
            format!("{what} is outside the safety fragment (it asks for something to happen eventually, which no finite prefix can refute); use G, X, W or R"),
        ))
    };
    Ok(match &f.kind {
        LtlKind::True => {
            if positive {
                Nnf::True
            } else {
                Nnf::False
            }
        }
        LtlKind::False => {
            if positive {
                Nnf::False
            } else {
                Nnf::True
            }
        }
        LtlKind::Prop(p) => Nnf::Lit(*p, positive),
        LtlKind::Not(a) => to_nnf(text, a, !positive)?,
        LtlKind::And(a, b) | LtlKind::Or(a, b) => {
            let parts = vec![to_nnf(text, a, positive)?, to_nnf(text, b, positive)?];
            let conjunction = matches!(f.kind, LtlKind::And(..)) == positive;
            if conjunction {
                Nnf::and(parts)
            } else {
                Nnf::or(parts)
            }
        }
        LtlKind::Implies(a, b) => {
            let parts = vec![to_nnf(text, a, !positive)?, to_nnf(text, b, positive)?];
            if positive {
                Nnf::or(parts)
            } else {
                Nnf::and(parts)
            }
        }
        LtlKind::Next(a) => Nnf::Next(Box::new(to_nnf(text, a, positive)?)),
        LtlKind::Globally(a) if positive => Nnf::Globally(Box::new(to_nnf(text, a, true)?)),
        LtlKind::Globally(_) => return outside("`!G` (= F !)"),
        LtlKind::Finally(a) if !positive => Nnf::Globally(Box::new(to_nnf(text, a, false)?)),
        LtlKind::Finally(_) => return outside("`F` (eventually)"),
        LtlKind::Until(a, b) if !positive => {
            // !(a U b) = (!a) R (!b)
            Nnf::Release(
                Box::new(to_nnf(text, a, false)?),
                Box::new(to_nnf(text, b, false)?),
            )
        }
        LtlKind::Until(..) => return outside("`U` (strong until)"),
        LtlKind::WeakUntil(a, b) if positive => Nnf::WeakUntil(
            Box::new(to_nnf(text, a, true)?),
            Box::new(to_nnf(text, b, true)?),
        ),
        LtlKind::WeakUntil(..) => return outside("`!W` (= U)"),
        LtlKind::Release(a, b) if positive => Nnf::Release(
            Box::new(to_nnf(text, a, true)?),
            Box::new(to_nnf(text, b, true)?),
        ),
        LtlKind::Release(..) => return outside("`!R` (= U)"),
    })
}

/// Direct recursive evaluation of the finite-prefix semantics (module doc) at position `i` of
/// `trace`: the quantifiers of G, W and R read literally over the prefix's positions. This is
/// the reference the compiled monitor is tested against; it is quadratic and not used at run
/// time.
pub fn holds_on_prefix(f: &Nnf, trace: &[Labels]) -> bool {
    eval(f, trace, 0)
}

fn eval(f: &Nnf, u: &[Labels], i: usize) -> bool {
    let n = u.len();
    if i >= n {
        // Beyond the prefix: pending, satisfied unless it is the constant false.
        return match f {
            Nnf::False => false,
            Nnf::And(v) => v.iter().all(|g| eval(g, u, i)),
            Nnf::Or(v) => v.iter().any(|g| eval(g, u, i)),
            _ => true,
        };
    }
    match f {
        Nnf::False => false,
        Nnf::True => true,
        Nnf::Lit(p, positive) => u[i].contains(*p) == *positive,
        Nnf::And(v) => v.iter().all(|g| eval(g, u, i)),
        Nnf::Or(v) => v.iter().any(|g| eval(g, u, i)),
        Nnf::Next(g) => eval(g, u, i + 1),
        // G g: g at every position of the prefix from i on.
        Nnf::Globally(g) => (i..n).all(|j| eval(g, u, j)),
        // a W b: b at some j with a on [i, j), or a on all of [i, n) (and then pending).
        Nnf::WeakUntil(a, b) => {
            (i..n).any(|j| eval(b, u, j) && (i..j).all(|k| eval(a, u, k)))
                || (i..n).all(|k| eval(a, u, k))
        }
        // a R b: at every j, b holds unless a held at some k in [i, j).
        Nnf::Release(a, b) => (i..n).all(|j| eval(b, u, j) || (i..j).any(|k| eval(a, u, k))),
    }
}

// ---- lexer and parser ------------------------------------------------------------------------

#[derive(Debug, Clone, PartialEq)]
enum TokKind {
    Ident(String),
    LParen,
    RParen,
    Not,
    And,
    Or,
    Implies,
    Unary(char),
    Binary(char),
    True,
    False,
}

impl fmt::Display for TokKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TokKind::Ident(s) => write!(f, "{s}"),
            TokKind::LParen => write!(f, "("),
            TokKind::RParen => write!(f, ")"),
            TokKind::Not => write!(f, "!"),
            TokKind::And => write!(f, "&"),
            TokKind::Or => write!(f, "|"),
            TokKind::Implies => write!(f, "->"),
            TokKind::Unary(c) | TokKind::Binary(c) => write!(f, "{c}"),
            TokKind::True => write!(f, "true"),
            TokKind::False => write!(f, "false"),
        }
    }
}

#[derive(Debug, Clone)]
struct Token {
    kind: TokKind,
    pos: usize,
    end: usize,
}

fn lex(text: &str) -> Result<Vec<Token>, LtlError> {
    let bytes = text.as_bytes();
    let mut tokens = Vec::new();
    let mut i = 0;
    while i < bytes.len() {
        let c = bytes[i];
        let start = i;
        let kind = match c {
            b' ' | b'\t' | b'\n' | b'\r' => {
                i += 1;
                continue;
            }
            b'(' => TokKind::LParen,
            b')' => TokKind::RParen,
            b'!' => TokKind::Not,
            b'&' => {
                if bytes.get(i + 1) == Some(&b'&') {
                    i += 1;
                }
                TokKind::And
            }
            b'|' => {
                if bytes.get(i + 1) == Some(&b'|') {
                    i += 1;
                }
                TokKind::Or
            }
            b'-' if bytes.get(i + 1) == Some(&b'>') => {
                i += 1;
                TokKind::Implies
            }
            c if c.is_ascii_alphabetic() || c == b'_' => {
                while i < bytes.len() && (bytes[i].is_ascii_alphanumeric() || bytes[i] == b'_') {
                    i += 1;
                }
                let word = &text[start..i];
                tokens.push(Token {
                    kind: match word {
                        "G" | "F" | "X" => TokKind::Unary(word.chars().next().expect("one")),
                        "U" | "W" | "R" => TokKind::Binary(word.chars().next().expect("one")),
                        "true" => TokKind::True,
                        "false" => TokKind::False,
                        _ => TokKind::Ident(word.to_string()),
                    },
                    pos: start,
                    end: i,
                });
                continue;
            }
            _ => {
                let ch = text[i..].chars().next().expect("in bounds");
                return Err(LtlError::at(
                    text,
                    i,
                    format!("unexpected character `{ch}`"),
                ));
            }
        };
        i += 1;
        tokens.push(Token {
            kind,
            pos: start,
            end: i,
        });
    }
    Ok(tokens)
}

struct Parser<'a> {
    text: &'a str,
    tokens: Vec<Token>,
    at: usize,
}

impl Parser<'_> {
    fn peek(&self) -> Option<&Token> {
        self.tokens.get(self.at)
    }

    fn next(&mut self) -> Option<Token> {
        let t = self.tokens.get(self.at).cloned();
        self.at += 1;
        t
    }

    fn end_pos(&self) -> usize {
        self.text.len()
    }

    fn node(kind: LtlKind, pos: usize, span: (usize, usize)) -> Ltl {
        Ltl { kind, pos, span }
    }

    /// implication := disjunction ("->" implication)?   (right associative, lowest precedence)
    fn implication(&mut self) -> Result<Ltl, LtlError> {
        let lhs = self.disjunction()?;
        if let Some(t) = self.peek().filter(|t| t.kind == TokKind::Implies) {
            let pos = t.pos;
            self.at += 1;
            let rhs = self.implication()?;
            let span = (lhs.span.0, rhs.span.1);
            return Ok(Self::node(
                LtlKind::Implies(Box::new(lhs), Box::new(rhs)),
                pos,
                span,
            ));
        }
        Ok(lhs)
    }

    /// disjunction := conjunction ("|" conjunction)*
    fn disjunction(&mut self) -> Result<Ltl, LtlError> {
        self.left_assoc(TokKind::Or, Self::conjunction, LtlKind::Or)
    }

    /// conjunction := binary ("&" binary)*
    fn conjunction(&mut self) -> Result<Ltl, LtlError> {
        self.left_assoc(TokKind::And, Self::binary, LtlKind::And)
    }

    /// `operand (op operand)*`, folded to the left.
    fn left_assoc(
        &mut self,
        op: TokKind,
        operand: fn(&mut Self) -> Result<Ltl, LtlError>,
        build: fn(Box<Ltl>, Box<Ltl>) -> LtlKind,
    ) -> Result<Ltl, LtlError> {
        let mut lhs = operand(self)?;
        while let Some(t) = self.peek().filter(|t| t.kind == op) {
            let pos = t.pos;
            self.at += 1;
            let rhs = operand(self)?;
            let span = (lhs.span.0, rhs.span.1);
            lhs = Self::node(build(Box::new(lhs), Box::new(rhs)), pos, span);
        }
        Ok(lhs)
    }

    /// binary := unary (("U" | "W" | "R") binary)?   (right associative)
    fn binary(&mut self) -> Result<Ltl, LtlError> {
        let lhs = self.unary()?;
        if let Some(Token {
            kind: TokKind::Binary(op),
            pos,
            ..
        }) = self.peek().cloned()
        {
            self.at += 1;
            let rhs = self.binary()?;
            let span = (lhs.span.0, rhs.span.1);
            let (a, b) = (Box::new(lhs), Box::new(rhs));
            let kind = match op {
                'U' => LtlKind::Until(a, b),
                'W' => LtlKind::WeakUntil(a, b),
                _ => LtlKind::Release(a, b),
            };
            return Ok(Self::node(kind, pos, span));
        }
        Ok(lhs)
    }

    fn unary(&mut self) -> Result<Ltl, LtlError> {
        let Some(tok) = self.next() else {
            return Err(LtlError::at(
                self.text,
                self.end_pos(),
                "the formula ends where an operand was expected".into(),
            ));
        };
        let op = match tok.kind {
            TokKind::Not => '!',
            TokKind::Unary(c) => c,
            _ => return self.atom(tok),
        };
        let inner = self.unary()?;
        let span = (tok.pos, inner.span.1);
        let inner = Box::new(inner);
        let kind = match op {
            '!' => LtlKind::Not(inner),
            'G' => LtlKind::Globally(inner),
            'F' => LtlKind::Finally(inner),
            _ => LtlKind::Next(inner),
        };
        Ok(Self::node(kind, tok.pos, span))
    }

    fn atom(&mut self, tok: Token) -> Result<Ltl, LtlError> {
        let span = (tok.pos, tok.end);
        match tok.kind {
            TokKind::True => Ok(Self::node(LtlKind::True, tok.pos, span)),
            TokKind::False => Ok(Self::node(LtlKind::False, tok.pos, span)),
            TokKind::Ident(name) => match Prop::from_name(&name) {
                Some(p) => Ok(Self::node(LtlKind::Prop(p), tok.pos, span)),
                None => {
                    let known: Vec<&str> = Prop::ALL.iter().map(|p| p.name()).collect();
                    Err(LtlError::at(
                        self.text,
                        tok.pos,
                        format!("unknown proposition `{name}` (known: {})", known.join(", ")),
                    ))
                }
            },
            TokKind::LParen => {
                let mut inner = self.implication()?;
                match self.next() {
                    Some(Token {
                        kind: TokKind::RParen,
                        end,
                        ..
                    }) => {
                        inner.span = (tok.pos, end);
                        Ok(inner)
                    }
                    Some(other) => Err(LtlError::at(
                        self.text,
                        other.pos,
                        format!(
                            "expected `)` to close the `(` at column {}, found `{}`",
                            tok.pos + 1,
                            other.kind
                        ),
                    )),
                    None => Err(LtlError::at(
                        self.text,
                        self.end_pos(),
                        format!("missing `)` to close the `(` at column {}", tok.pos + 1),
                    )),
                }
            }
            other => Err(LtlError::at(
                self.text,
                tok.pos,
                format!("expected a proposition, `(`, `!`, G, F or X, found `{other}`"),
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_spec_has_four_clauses() {
        let spec = Spec::default();
        let texts: Vec<&str> = spec.clauses().iter().map(|c| c.text.as_str()).collect();
        assert_eq!(
            texts,
            [
                "G(above_floor | stopped)",
                "G(within_limit)",
                "G(traction & !creep -> X !braking)",
                "G(braking & !creep -> X !traction)"
            ]
        );
        let lit = |p, b| Nnf::Lit(p, b);
        assert_eq!(
            spec.clauses()[2].formula,
            Nnf::Globally(Box::new(Nnf::or(vec![
                Nnf::or(vec![lit(Prop::Traction, false), lit(Prop::Creep, true)]),
                Nnf::Next(Box::new(lit(Prop::Braking, false)))
            ])))
        );
        let strict = Spec::parse(STRICT_SWITCHING_SPEC).unwrap();
        assert_eq!(strict.clauses()[3].text, "G(braking -> X !traction)");
    }

    #[test]
    fn precedence_and_associativity() {
        let f = Spec::parse("traction & coasting | braking -> stopped").unwrap();
        // ((t & c) | b) -> s  ==  !t | !c | !b ... as NNF: (!(t&c) & !b) | s
        let n = |p| Nnf::Lit(p, false);
        assert_eq!(
            f.formula(),
            Nnf::or(vec![
                Nnf::and(vec![
                    Nnf::or(vec![n(Prop::Traction), n(Prop::Coasting)]),
                    n(Prop::Braking)
                ]),
                Nnf::Lit(Prop::Stopped, true)
            ])
        );
    }

    #[test]
    fn errors_carry_the_column() {
        let cases = [
            (
                "G(within_limit) & G(speeding)",
                21,
                "unknown proposition `speeding`",
            ),
            ("G(within_limit", 15, "missing `)`"),
            ("G(within_limit) &", 18, "ends where an operand"),
            ("F stopped", 1, "outside the safety fragment"),
            ("G(traction U braking)", 12, "outside the safety fragment"),
            ("!G(stopped)", 2, "outside the safety fragment"),
            ("G(a$b)", 4, "unexpected character"),
            ("stopped stopped", 9, "after a complete formula"),
        ];
        for (text, column, needle) in cases {
            let e = Spec::parse(text).expect_err(text);
            assert_eq!(e.column, column, "{text}: {e}");
            assert!(e.problem.contains(needle), "{text}: {e}");
        }
    }

    #[test]
    fn negated_until_is_a_safe_release() {
        let f = Spec::parse("!(traction U braking)").unwrap();
        assert!(matches!(f.formula(), Nnf::Release(..)));
    }

    #[test]
    fn prefix_semantics_of_next_and_weak_until() {
        let t = Labels::default().with(Prop::Traction);
        let b = Labels::default().with(Prop::Braking);
        let c = Labels::default().with(Prop::Coasting);
        let spec = Spec::parse("G(traction -> X !braking)").unwrap().formula();
        assert!(holds_on_prefix(&spec, &[t]));
        assert!(holds_on_prefix(&spec, &[t, c, b]));
        assert!(!holds_on_prefix(&spec, &[t, b]));
        let w = Spec::parse("coasting W braking").unwrap().formula();
        assert!(holds_on_prefix(&w, &[c, c]));
        assert!(holds_on_prefix(&w, &[c, b, t]));
        assert!(!holds_on_prefix(&w, &[c, t]));
        let xf = Spec::parse("X false").unwrap().formula();
        assert!(holds_on_prefix(&xf, &[]));
        assert!(!holds_on_prefix(&xf, &[c]));
    }
}
