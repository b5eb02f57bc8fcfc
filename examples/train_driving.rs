//! Train the driving (low-level) controller: one herder, one target (paper §"Driving sub-task").
//!
//! ```text
//! cargo run --release --example train_driving -- --seed 0 --out runs/driving
//! ```
//!
//! Defaults are the paper's (Table "Hyperparameters"): learning rate 1e-4, batch 64, γ 0.99,
//! ε = 0.1 constant, buffer 10,000 with 1,000 minimum, target update C = 1, network 6-128-64-25,
//! N_h = 2000, N_t = 200, at most E = 2000 episodes, quadrant-balanced initial conditions and the
//! early stop "10 consecutive successes in each quadrant, 40 in a row overall".
//! What the paper leaves open, and our choice: the loss (MSE), the optimiser (Adam), what C
//! counts (episodes: the target network is synchronised every C episodes), and the size of the
//! initial-condition square (`--ic-half-width`, default L/2 = 50).
//!
//! Every `--eval-every` episodes the greedy network is evaluated on the validation protocol (on a
//! seed stream apart from the validation seeds) and the best one is kept: DQN's last network is
//! often not its best. With `--eval-p2p-episodes N` it is also evaluated as the driver of P2P on
//! 2h5t, and the mean of the two success rates decides.
//!
//! Beyond the paper: `--init FILE` fine-tunes an existing network, and `--ic-half-widths 50,100`
//! cycles the initial-condition square's size (every four episodes), so the network also sees
//! the far-away states that multi-target episodes reach; pair it with a longer `--horizon`.
//! Writes into `--out`: `driving.safetensors` (the result), `driving-last.*` (a dqn-core checkpoint
//! of the final agent), `run.json` (provenance, config, summary), `episodes.csv` (one row per episode),
//! and `learning_curve.svg/.png` (cumulative reward per episode, moving average of 100).
//! With `--ship-to DIR` it also writes `DIR/driving.safetensors` + `DIR/driving.json`.
//!
//! Resumable: a full checkpoint goes to `--out`/resume every `--checkpoint-every` episodes and
//! when the run stops (`--max-seconds`, SIGINT); `--resume DIR` continues it, ending with the
//! same networks byte for byte. The trainer is the library's
//! [`shepherd_rl::training::driving`] module; this file is its command line.
fn main() {
    shepherd_rl::cli::main(shepherd_rl::training::driving::cli_main);
}
