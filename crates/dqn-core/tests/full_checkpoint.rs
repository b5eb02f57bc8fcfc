//! `save_full` / `load_full`: a resumed agent continues bit for bit, and torn or foreign
//! checkpoint sets are refused.
use std::path::PathBuf;

use dqn_core::{
    DqnAgent, DqnConfig, DqnError, Exploration, ReplayBuffer, Transition, checkpoint_paths,
    replay_path,
};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dqn-full-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn config() -> DqnConfig {
    DqnConfig {
        learning_rate: 1e-3,
        // Small enough that the ring wraps during the test.
        buffer_size: 50,
        learning_starts: 8,
        batch_size: 8,
        train_freq: 2,
        target_update_interval: 7,
        hidden_sizes: vec![16, 8],
        exploration: Exploration::Linear {
            initial: 1.0,
            final_eps: 0.1,
            decay_steps: 60,
        },
        double_dqn: true,
        seed: 7,
        ..DqnConfig::default()
    }
}

/// Step `i` of a made-up environment: the observation depends on `i` only, the reward on the
/// action the agent took, so the run depends on the agent's exploration stream.
fn run_steps(agent: &mut DqnAgent, steps: std::ops::Range<u64>) {
    for i in steps {
        let mut env = ChaCha8Rng::seed_from_u64(i);
        let obs: Vec<f32> = (0..3).map(|_| env.random_range(-1.0..1.0)).collect();
        let next_obs: Vec<f32> = (0..3).map(|_| env.random_range(-1.0..1.0)).collect();
        let action = agent.act(&obs).unwrap();
        agent
            .observe(Transition {
                obs,
                action,
                reward: if action == (i % 4) as usize {
                    1.0
                } else {
                    -0.25
                },
                next_obs,
                terminated: i % 13 == 12,
                truncated: i % 29 == 28,
            })
            .unwrap();
    }
}

#[test]
fn a_resumed_agent_ends_bit_identical_to_the_uninterrupted_one() {
    let dir = tmp_dir("resume");
    let mut straight = DqnAgent::new(3, 4, config()).unwrap();
    run_steps(&mut straight, 0..200);

    let mut first = DqnAgent::new(3, 4, config()).unwrap();
    run_steps(&mut first, 0..117);
    first.save_full(dir.join("mid")).unwrap();
    drop(first);
    let mut resumed = DqnAgent::load_full(dir.join("mid")).unwrap();
    run_steps(&mut resumed, 117..200);

    let bits = |v: Vec<f32>| v.into_iter().map(f32::to_bits).collect::<Vec<_>>();
    assert_eq!(
        bits(resumed.online_parameters().unwrap()),
        bits(straight.online_parameters().unwrap())
    );
    assert_eq!(
        bits(resumed.target_parameters().unwrap()),
        bits(straight.target_parameters().unwrap())
    );
    assert_eq!(resumed.buffer(), straight.buffer());
    assert_eq!(resumed.num_updates(), straight.num_updates());
    assert_eq!(resumed.exploration_rate(), straight.exploration_rate());
    // A plain `save` + `load` loses the buffer, so the same continuation differs.
    let mut first = DqnAgent::new(3, 4, config()).unwrap();
    run_steps(&mut first, 0..117);
    first.save(dir.join("plain")).unwrap();
    let mut lossy = DqnAgent::load(dir.join("plain")).unwrap();
    assert!(lossy.buffer().is_empty());
    run_steps(&mut lossy, 117..200);
    assert_ne!(
        bits(lossy.online_parameters().unwrap()),
        bits(straight.online_parameters().unwrap())
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

fn bad_checkpoint(r: Result<DqnAgent, DqnError>) -> String {
    match r {
        Err(e @ DqnError::BadCheckpoint { .. }) => e.to_string(),
        Err(e) => panic!("expected BadCheckpoint, got {e}"),
        Ok(_) => panic!("expected an error"),
    }
}

#[test]
fn torn_and_foreign_sets_are_refused() {
    let dir = tmp_dir("torn");
    let mut agent = DqnAgent::new(3, 4, config()).unwrap();
    run_steps(&mut agent, 0..30);
    agent.save_full(dir.join("a")).unwrap();
    let old_replay = std::fs::read(replay_path(dir.join("a"))).unwrap();
    run_steps(&mut agent, 30..40);
    agent.save_full(dir.join("a")).unwrap();
    // A kill between the buffer file and the sidecar of a later save: an older buffer.
    std::fs::write(replay_path(dir.join("a")), &old_replay).unwrap();
    let msg = bad_checkpoint(DqnAgent::load_full(dir.join("a")));
    assert!(msg.contains("not from the same save"), "{msg}");
    // A checkpoint written by `save` has no buffer to resume from.
    agent.save(dir.join("b")).unwrap();
    let msg = bad_checkpoint(DqnAgent::load_full(dir.join("b")));
    assert!(msg.contains("save_full"), "{msg}");
    // `load` still reads a full checkpoint (the buffer file is ignored).
    agent.save_full(dir.join("c")).unwrap();
    assert!(DqnAgent::load(dir.join("c")).unwrap().buffer().is_empty());
    // Garbage in the buffer file.
    std::fs::write(replay_path(dir.join("c")), b"not a buffer").unwrap();
    bad_checkpoint(DqnAgent::load_full(dir.join("c")));
    // A buffer whose actions the agent does not have (the sidecar's count matches).
    agent.save_full(dir.join("e")).unwrap();
    let mut foreign = ReplayBuffer::new(50, 3).unwrap();
    for i in 0..40 {
        foreign
            .push(Transition {
                obs: vec![0.0; 3],
                action: if i == 17 { 9 } else { 1 },
                reward: 0.0,
                next_obs: vec![0.0; 3],
                terminated: false,
                truncated: false,
            })
            .unwrap();
    }
    let bytes = foreign.to_safetensors_bytes().unwrap();
    std::fs::write(replay_path(dir.join("e")), bytes).unwrap();
    let msg = bad_checkpoint(DqnAgent::load_full(dir.join("e")));
    assert!(msg.contains("action 9"), "{msg}");
    // A missing training-state file.
    agent.save_full(dir.join("d")).unwrap();
    std::fs::remove_file(checkpoint_paths(dir.join("d")).1).unwrap();
    bad_checkpoint(DqnAgent::load_full(dir.join("d")));
    std::fs::remove_dir_all(&dir).unwrap();
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Any buffer (empty, partly filled, wrapped any number of times) round-trips exactly,
    /// and sampling from the copy draws the same batches.
    #[test]
    fn buffers_round_trip(capacity in 1usize..20, obs_dim in 1usize..5, pushes in 0u64..70, seed: u64) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut buf = ReplayBuffer::new(capacity, obs_dim).unwrap();
        for _ in 0..pushes {
            buf.push(Transition {
                obs: (0..obs_dim).map(|_| rng.random_range(-1e3..1e3)).collect(),
                action: rng.random_range(0..1000),
                reward: rng.random_range(-1.0..1.0),
                next_obs: (0..obs_dim).map(|_| rng.random_range(-1e3..1e3)).collect(),
                terminated: rng.random_bool(0.3),
                truncated: rng.random_bool(0.3),
            }).unwrap();
        }
        let back = ReplayBuffer::from_safetensors_bytes(&buf.to_safetensors_bytes().unwrap()).unwrap();
        prop_assert_eq!(&back, &buf);
        if !buf.is_empty() {
            let (mut r1, mut r2) = (ChaCha8Rng::seed_from_u64(seed), ChaCha8Rng::seed_from_u64(seed));
            prop_assert_eq!(buf.sample(16, &mut r1).unwrap(), back.sample(16, &mut r2).unwrap());
        }
    }
}

/// The authors' conventions: target copies every N gradient steps, ε ticking per gradient
/// step, minibatches of distinct transitions.
#[test]
fn gradient_step_clocks_and_distinct_minibatches() {
    use dqn_core::{ExplorationClock, ReplaySampling, TargetUpdateUnit};
    let cfg = DqnConfig {
        target_update_unit: TargetUpdateUnit::GradientSteps,
        target_update_interval: 10,
        exploration_clock: ExplorationClock::GradientSteps,
        replay_sampling: ReplaySampling::WithoutReplacement,
        train_freq: 1,
        ..config()
    };
    let mut agent = DqnAgent::new(3, 4, cfg.clone()).unwrap();
    run_steps(&mut agent, 0..100);
    // Learning starts once 8 transitions are stored: 93 gradient steps in 100 observations.
    assert_eq!(agent.num_updates(), 93);
    assert_eq!(agent.exploration_ticks(), 93);
    assert_eq!(agent.num_target_updates(), 9);
    // Resuming works with these clocks too.
    let dir = tmp_dir("clocks");
    let mut straight = DqnAgent::new(3, 4, cfg.clone()).unwrap();
    run_steps(&mut straight, 0..160);
    agent.save_full(dir.join("a")).unwrap();
    let mut resumed = DqnAgent::load_full(dir.join("a")).unwrap();
    run_steps(&mut resumed, 100..160);
    assert_eq!(
        resumed.online_parameters().unwrap(),
        straight.online_parameters().unwrap()
    );
    std::fs::remove_dir_all(&dir).unwrap();
    // Distinct slots in every minibatch; too few transitions is an error, not a panic.
    let mut buf = ReplayBuffer::new(40, 1).unwrap();
    for i in 0..25 {
        buf.push(Transition {
            obs: vec![i as f32],
            action: 0,
            reward: 0.0,
            next_obs: vec![0.0],
            terminated: false,
            truncated: false,
        })
        .unwrap();
    }
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut b = dqn_core::Batch::default();
    for _ in 0..50 {
        buf.sample_distinct_into(25, &mut rng, &mut b).unwrap();
        let mut idx = b.indices.clone();
        idx.sort_unstable();
        assert_eq!(idx, (0..25).collect::<Vec<_>>());
    }
    assert!(matches!(
        buf.sample_distinct_into(26, &mut rng, &mut b),
        Err(DqnError::NotEnoughSamples { .. })
    ));
}

/// The buffer's file is the same bytes every time: its header's metadata keys are sorted
/// (safetensors takes them as a `HashMap`, whose order changes with each map's hasher).
#[test]
fn a_buffer_always_gives_the_same_bytes() {
    let mut buf = ReplayBuffer::new(10, 2).unwrap();
    for i in 0..13 {
        buf.push(Transition {
            obs: vec![i as f32, 1.0],
            action: i % 3,
            reward: -(i as f32),
            next_obs: vec![0.5, i as f32],
            terminated: i % 4 == 0,
            truncated: false,
        })
        .unwrap();
    }
    let first = buf.to_safetensors_bytes().unwrap();
    for _ in 0..32 {
        assert_eq!(buf.to_safetensors_bytes().unwrap(), first);
    }
    let n = u64::from_le_bytes(first[..8].try_into().unwrap()) as usize;
    let header = std::str::from_utf8(&first[8..8 + n]).unwrap();
    let keys = ["capacity", "format", "obs_dim", "pos", "total_pushed"];
    let at: Vec<usize> = keys
        .iter()
        .map(|k| header.find(&format!("\"{k}\"")).unwrap())
        .collect();
    assert!(at.windows(2).all(|w| w[0] < w[1]), "{header}");
    assert!(
        header.starts_with("{\"__metadata__\":{\"capacity\""),
        "{header}"
    );
    assert_eq!(ReplayBuffer::from_safetensors_bytes(&first).unwrap(), buf);
}
