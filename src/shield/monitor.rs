//! The compiled safety automaton: the finite-state reactive system's states `Q` (section III.A).
//!
//! Each clause of the [`Spec`] is compiled by *formula progression*: a state is the canonical
//! formula that must still hold on the rest of the trace, reading a letter (a [`Labels`] set)
//! rewrites it (`prog(G f, l) = prog(f, l) & G f`, ...), and the state `false` rejects. Canonical
//! `&`/`|` (sorted, deduplicated) make the reachable set finite for the safety fragment; a cap
//! turns a pathological formula into an error instead of a hang. The clause automata are then
//! combined into one product table (all rejecting tuples merged into one sink), so a run-time
//! step is a single table lookup, while the clause components stay available to name which
//! conjunct an intervention would have violated.

use std::collections::HashMap;

use super::ltl::{Labels, Nnf, Spec, N_LETTERS};

/// A monitor state (index into the product table).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct MonitorState(pub u16);

/// Most states one clause or the product may have.
pub const MAX_STATES: usize = 4096;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("safety spec clause `{clause}` compiles to more than {MAX_STATES} monitor states")]
pub struct TooLarge {
    pub clause: String,
}

/// `prog(f, l)`: what must hold from the next position on, given `f` must hold now and the
/// current letter is `l`.
pub fn progress(f: &Nnf, l: Labels) -> Nnf {
    match f {
        Nnf::False => Nnf::False,
        Nnf::True => Nnf::True,
        Nnf::Lit(p, positive) => {
            if l.contains(*p) == *positive {
                Nnf::True
            } else {
                Nnf::False
            }
        }
        Nnf::And(v) => Nnf::and(v.iter().map(|g| progress(g, l)).collect()),
        Nnf::Or(v) => Nnf::or(v.iter().map(|g| progress(g, l)).collect()),
        Nnf::Next(g) => (**g).clone(),
        Nnf::Globally(g) => Nnf::and(vec![progress(g, l), f.clone()]),
        Nnf::WeakUntil(a, b) => Nnf::or(vec![
            progress(b, l),
            Nnf::and(vec![progress(a, l), f.clone()]),
        ]),
        Nnf::Release(a, b) => Nnf::and(vec![
            progress(b, l),
            Nnf::or(vec![progress(a, l), f.clone()]),
        ]),
    }
}

/// The deterministic automaton of one clause; state 0 is the initial formula.
#[derive(Debug, Clone)]
struct ClauseAutomaton {
    states: Vec<Nnf>,
    table: Vec<u16>,
}

impl ClauseAutomaton {
    fn compile(clause_text: &str, formula: &Nnf) -> Result<ClauseAutomaton, TooLarge> {
        let mut index: HashMap<Nnf, u16> = HashMap::new();
        let mut states = vec![formula.clone()];
        index.insert(formula.clone(), 0);
        let mut table = Vec::new();
        let mut next = 0;
        while next < states.len() {
            let f = states[next].clone();
            for letter in 0..N_LETTERS {
                let g = progress(&f, Labels(letter as u8));
                let id = match index.get(&g) {
                    Some(&id) => id,
                    None => {
                        if states.len() >= MAX_STATES {
                            return Err(TooLarge {
                                clause: clause_text.to_string(),
                            });
                        }
                        let id = states.len() as u16;
                        index.insert(g.clone(), id);
                        states.push(g);
                        id
                    }
                };
                table.push(id);
            }
            next += 1;
        }
        Ok(ClauseAutomaton { states, table })
    }

    #[inline]
    fn step(&self, s: u16, l: Labels) -> u16 {
        self.table[s as usize * N_LETTERS + l.0 as usize]
    }

    fn rejects(&self, s: u16) -> bool {
        self.states[s as usize] == Nnf::False
    }
}

/// The product of the clause automata: one table over all letters, state 0 the rejecting sink.
#[derive(Debug, Clone)]
pub struct Monitor {
    table: Vec<u16>,
    /// Per product state, the clause automata's states (empty for the sink).
    components: Vec<Vec<u16>>,
    clauses: Vec<ClauseAutomaton>,
    clause_texts: Vec<String>,
}

const REJECT: u16 = 0;
const INITIAL: u16 = 1;

impl Monitor {
    pub fn compile(spec: &Spec) -> Result<Monitor, TooLarge> {
        let clauses = spec
            .clauses()
            .iter()
            .map(|c| ClauseAutomaton::compile(&c.text, &c.formula))
            .collect::<Result<Vec<_>, _>>()?;
        let clause_texts: Vec<String> = spec.clauses().iter().map(|c| c.text.clone()).collect();
        let start: Vec<u16> = vec![0; clauses.len()];
        let mut components: Vec<Vec<u16>> = vec![Vec::new(), start.clone()];
        let mut index: HashMap<Vec<u16>, u16> = HashMap::new();
        index.insert(start, INITIAL);
        let mut table = vec![REJECT; N_LETTERS]; // the sink loops on itself
                                                 // The initial state may already reject (a clause that is `false`).
        let mut next = 1;
        while next < components.len() {
            let tuple = components[next].clone();
            let dead = tuple.iter().zip(&clauses).any(|(&s, c)| c.rejects(s));
            for letter in 0..N_LETTERS {
                if dead {
                    table.push(REJECT);
                    continue;
                }
                let succ: Vec<u16> = tuple
                    .iter()
                    .zip(&clauses)
                    .map(|(&s, c)| c.step(s, Labels(letter as u8)))
                    .collect();
                if succ.iter().zip(&clauses).any(|(&s, c)| c.rejects(s)) {
                    table.push(REJECT);
                    continue;
                }
                let id = match index.get(&succ) {
                    Some(&id) => id,
                    None => {
                        if components.len() >= MAX_STATES {
                            return Err(TooLarge {
                                clause: spec.text().to_string(),
                            });
                        }
                        let id = components.len() as u16;
                        index.insert(succ.clone(), id);
                        components.push(succ);
                        id
                    }
                };
                table.push(id);
            }
            next += 1;
        }
        Ok(Monitor {
            table,
            components,
            clauses,
            clause_texts,
        })
    }

    /// `q_0`: nothing read yet.
    pub fn initial(&self) -> MonitorState {
        if self.initial_is_dead() {
            MonitorState(REJECT)
        } else {
            MonitorState(INITIAL)
        }
    }

    fn initial_is_dead(&self) -> bool {
        self.components[INITIAL as usize]
            .iter()
            .zip(&self.clauses)
            .any(|(&s, c)| c.rejects(s))
    }

    /// The product's transition table, `[q * N_LETTERS + letter]` (an exported controller stores
    /// it and checks it against the spec it compiles).
    pub fn table(&self) -> &[u16] {
        &self.table
    }

    /// `delta(q, l)`: one table lookup.
    #[inline]
    pub fn step(&self, q: MonitorState, l: Labels) -> MonitorState {
        MonitorState(self.table[q.0 as usize * N_LETTERS + l.0 as usize])
    }

    #[inline]
    pub fn is_reject(&self, q: MonitorState) -> bool {
        q.0 == REJECT
    }

    /// Number of states including the rejecting sink.
    pub fn n_states(&self) -> usize {
        self.components.len()
    }

    /// The clauses that reading `l` in `q` violates (empty if the step is allowed).
    pub fn violated_clauses(&self, q: MonitorState, l: Labels) -> Vec<usize> {
        let Some(tuple) = self.components.get(q.0 as usize).filter(|t| !t.is_empty()) else {
            return Vec::new();
        };
        let mut violated = Vec::new();
        for (i, (&s, c)) in tuple.iter().zip(&self.clauses).enumerate() {
            if c.rejects(c.step(s, l)) {
                violated.push(i);
            }
        }
        violated
    }

    pub fn clause_text(&self, clause: usize) -> &str {
        &self.clause_texts[clause]
    }

    pub fn n_clauses(&self) -> usize {
        self.clause_texts.len()
    }
}

#[cfg(test)]
mod tests {
    use super::super::ltl::{holds_on_prefix, Prop};
    use super::*;

    fn labels(props: &[Prop]) -> Labels {
        props.iter().fold(Labels::default(), |l, p| l.with(*p))
    }

    #[test]
    fn the_default_spec_remembers_the_last_mode() {
        let spec = Spec::default();
        let m = Monitor::compile(&spec).unwrap();
        // The sink, the initial state (= after coasting), after traction, after braking, and
        // after a (contradictory) letter holding both modes.
        assert_eq!(m.n_states(), 5, "{m:?}");
        let ok = |mode| labels(&[mode, Prop::WithinLimit, Prop::AboveFloor]);
        let q = m.step(m.initial(), ok(Prop::Traction));
        assert!(!m.is_reject(q));
        assert_eq!(m.violated_clauses(q, ok(Prop::Braking)), vec![2]);
        let q2 = m.step(q, ok(Prop::Coasting));
        assert!(!m.is_reject(m.step(q2, ok(Prop::Braking))));
        let over = labels(&[Prop::Coasting, Prop::Overspeed, Prop::AboveFloor]);
        assert_eq!(m.violated_clauses(q2, over), vec![1]);
        let stopped = labels(&[Prop::Braking, Prop::WithinLimit, Prop::Stopped]);
        assert!(!m.is_reject(m.step(q2, stopped)));
        let slow = labels(&[Prop::Coasting, Prop::WithinLimit]);
        assert_eq!(m.violated_clauses(q2, slow), vec![0]);
    }

    #[test]
    fn progression_matches_the_recursive_evaluator_on_small_traces() {
        let spec = Spec::parse("G(traction -> X X !braking) & (coasting W stopped)").unwrap();
        let m = Monitor::compile(&spec).unwrap();
        let f = spec.formula();
        // Every trace of length 4 over a 3-letter sub-alphabet.
        let letters = [
            labels(&[Prop::Traction]),
            labels(&[Prop::Braking, Prop::Coasting]),
            labels(&[Prop::Stopped]),
        ];
        for code in 0..81 {
            let trace: Vec<Labels> = (0..4)
                .map(|i| letters[(code / 3usize.pow(i)) % 3])
                .collect();
            let mut q = m.initial();
            for n in 1..=4 {
                q = m.step(q, trace[n - 1]);
                assert_eq!(
                    !m.is_reject(q),
                    holds_on_prefix(&f, &trace[..n]),
                    "{trace:?}[..{n}]"
                );
            }
        }
    }

    #[test]
    fn a_false_clause_rejects_from_the_start() {
        let m = Monitor::compile(&Spec::parse("false & G(stopped)").unwrap()).unwrap();
        assert!(m.is_reject(m.initial()));
    }
}
