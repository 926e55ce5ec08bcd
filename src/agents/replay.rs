//! The replay buffer D of section III.C: a FIFO of transitions `(s, a, r, s', d)` (the oldest is
//! overwritten once full) from which minibatches are drawn uniformly with replacement.

use ndarray::{Array1, Array2};
use rand_core::Rng;

/// One transition; `done` is true when `s'` is terminal (no bootstrapping from it).
#[derive(Debug, Clone, PartialEq)]
pub struct Experience {
    pub obs: Vec<f32>,
    pub action: f32,
    pub reward: f32,
    pub next_obs: Vec<f32>,
    pub done: bool,
}

/// A sampled minibatch, rows aligned.
#[derive(Debug, Clone, PartialEq)]
pub struct Minibatch {
    pub obs: Array2<f32>,
    pub action: Array1<f32>,
    pub reward: Array1<f32>,
    pub next_obs: Array2<f32>,
    /// 1 for terminal transitions, else 0.
    pub done: Array1<f32>,
}

impl Minibatch {
    pub fn zeros(batch: usize, obs_dim: usize) -> Minibatch {
        Minibatch {
            obs: Array2::zeros((batch, obs_dim)),
            action: Array1::zeros(batch),
            reward: Array1::zeros(batch),
            next_obs: Array2::zeros((batch, obs_dim)),
            done: Array1::zeros(batch),
        }
    }

    pub fn len(&self) -> usize {
        self.action.len()
    }

    pub fn is_empty(&self) -> bool {
        self.action.is_empty()
    }

    /// Row `r` as a transition.
    pub fn experience(&self, r: usize) -> Experience {
        Experience {
            obs: self.obs.row(r).to_vec(),
            action: self.action[r],
            reward: self.reward[r],
            next_obs: self.next_obs.row(r).to_vec(),
            done: self.done[r] > 0.5,
        }
    }
}

/// FIFO ring of transitions in flat storage.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayBuffer {
    obs_dim: usize,
    capacity: usize,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    action: Vec<f32>,
    reward: Vec<f32>,
    done: Vec<f32>,
    /// Where the next transition goes once full.
    head: usize,
}

impl ReplayBuffer {
    pub fn new(obs_dim: usize, capacity: usize) -> ReplayBuffer {
        assert!(capacity > 0, "replay capacity must be positive");
        ReplayBuffer {
            obs_dim,
            capacity,
            obs: Vec::new(),
            next_obs: Vec::new(),
            action: Vec::new(),
            reward: Vec::new(),
            done: Vec::new(),
            head: 0,
        }
    }

    pub fn len(&self) -> usize {
        self.action.len()
    }

    pub fn is_empty(&self) -> bool {
        self.action.is_empty()
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    pub fn push(&mut self, e: &Experience) {
        assert_eq!(e.obs.len(), self.obs_dim, "observation width");
        assert_eq!(e.next_obs.len(), self.obs_dim, "observation width");
        let d = f32::from(u8::from(e.done));
        if self.len() < self.capacity {
            self.obs.extend_from_slice(&e.obs);
            self.next_obs.extend_from_slice(&e.next_obs);
            self.action.push(e.action);
            self.reward.push(e.reward);
            self.done.push(d);
        } else {
            let i = self.head;
            let span = i * self.obs_dim..(i + 1) * self.obs_dim;
            self.obs[span.clone()].copy_from_slice(&e.obs);
            self.next_obs[span].copy_from_slice(&e.next_obs);
            self.action[i] = e.action;
            self.reward[i] = e.reward;
            self.done[i] = d;
            self.head = (i + 1) % self.capacity;
        }
    }

    /// The `i`-th oldest transition still stored.
    pub fn get(&self, i: usize) -> Experience {
        let j = if self.len() < self.capacity {
            i
        } else {
            (self.head + i) % self.capacity
        };
        let span = j * self.obs_dim..(j + 1) * self.obs_dim;
        Experience {
            obs: self.obs[span.clone()].to_vec(),
            action: self.action[j],
            reward: self.reward[j],
            next_obs: self.next_obs[span].to_vec(),
            done: self.done[j] > 0.5,
        }
    }

    /// Fills `out` with transitions drawn uniformly with replacement.
    pub fn sample_into(&self, rng: &mut impl Rng, out: &mut Minibatch) {
        assert!(!self.is_empty(), "sampling an empty replay buffer");
        let n = self.len() as u64;
        let d = self.obs_dim;
        for r in 0..out.len() {
            // Multiply-shift maps 64 random bits onto [0, n) (bias below 2^-40 for our sizes).
            let j = (((rng.next_u64() >> 32) * n) >> 32) as usize;
            let src = j * d..(j + 1) * d;
            for (dst, &x) in out.obs.row_mut(r).iter_mut().zip(&self.obs[src.clone()]) {
                *dst = x;
            }
            for (dst, &x) in out.next_obs.row_mut(r).iter_mut().zip(&self.next_obs[src]) {
                *dst = x;
            }
            out.action[r] = self.action[j];
            out.reward[r] = self.reward[j];
            out.done[r] = self.done[j];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_chacha::ChaCha8Rng;
    use rand_core::SeedableRng;

    fn exp(i: usize) -> Experience {
        Experience {
            obs: vec![i as f32, 0.0],
            action: i as f32,
            reward: -(i as f32),
            next_obs: vec![i as f32 + 1.0, 0.0],
            done: i.is_multiple_of(2),
        }
    }

    #[test]
    fn fifo_overwrites_the_oldest() {
        let mut b = ReplayBuffer::new(2, 3);
        for i in 0..5 {
            b.push(&exp(i));
        }
        assert_eq!(b.len(), 3);
        assert_eq!(
            (0..3).map(|i| b.get(i).action).collect::<Vec<_>>(),
            [2.0, 3.0, 4.0]
        );
    }

    #[test]
    fn samples_are_stored_rows_and_deterministic() {
        let mut b = ReplayBuffer::new(2, 10);
        for i in 0..7 {
            b.push(&exp(i));
        }
        let mut m1 = Minibatch::zeros(64, 2);
        let mut m2 = Minibatch::zeros(64, 2);
        b.sample_into(&mut ChaCha8Rng::seed_from_u64(3), &mut m1);
        b.sample_into(&mut ChaCha8Rng::seed_from_u64(3), &mut m2);
        assert_eq!(m1, m2);
        for r in 0..64 {
            let i = m1.action[r] as usize;
            assert!(i < 7);
            assert_eq!(m1.obs[[r, 0]], i as f32);
            assert_eq!(m1.next_obs[[r, 0]], i as f32 + 1.0);
            assert_eq!(m1.done[r], if i.is_multiple_of(2) { 1.0 } else { 0.0 });
        }
        let distinct: std::collections::BTreeSet<usize> =
            m1.action.iter().map(|&a| a as usize).collect();
        assert_eq!(distinct.len(), 7, "64 draws cover all 7 rows");
    }
}
