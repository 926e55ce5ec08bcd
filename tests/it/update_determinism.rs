//! Updates with the paper's networks (4 x 256, batch 256) go through the full register tiles of
//! `nn::kernels` (the small networks of the agents' unit tests mostly take its narrow paths): two
//! agents built and updated alike end with the same bits, and the updates did change the weights.

use ssa_drl::bench::filled_agent;

fn weights_after(algorithm: &str, updates: usize) -> Vec<u8> {
    let mut agent = filled_agent(algorithm, 512);
    for _ in 0..updates {
        agent.update();
    }
    agent.checkpoint().to_bytes().expect("checkpoint encodes")
}

#[test]
fn paper_sized_updates_are_bit_identical_run_to_run() {
    for algorithm in ["ddpg", "sac"] {
        let once = weights_after(algorithm, 2);
        assert_eq!(once, weights_after(algorithm, 2), "{algorithm}");
        assert_ne!(
            once,
            weights_after(algorithm, 0),
            "{algorithm}: updates change weights"
        );
    }
}
