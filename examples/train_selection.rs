//! Train the target-selection (high-level) network: one herder, five targets (paper §"Target
//! selection sub-task"), using a trained driving network as the low-level controller.
//!
//! ```text
//! cargo run --release --example train_selection -- --driver runs/driving/driving.safetensors --out runs/selection
//! ```
//!
//! Defaults are the paper's: network 12-512-256-5, reward eq. `reward_nhmt` with k5 = 1, n_w = 100,
//! N_h = 10,000, N_t = 200, learning rate 1e-4, batch 32, γ 0.99, ε = 0.05 decaying by 1e-5 per
//! decision (ε_k = max(0.01, 0.05·(1 − 1e-5)^k)), buffer 50,000 with 1,000 minimum, target update
//! every C = 10 episodes, E = 20,000. Our choices where the paper is silent: MSE loss, Adam,
//! C counts episodes, the learner sees the window reward times 1/n_w (`--reward-scale`), and
//! training initial conditions are the validation law (radius-uniform disc of radius L/2).
//! Writes `selection.safetensors` (+ dqn-core checkpoint files), `run.json`, `episodes.csv`,
//! `learning_curve.svg/.png` into `--out`.
fn main() {
    shepherd_rl::cli::main(run);
}

fn run() -> anyhow::Result<()> {
    shepherd_rl::training::cli_main(&[])
}
