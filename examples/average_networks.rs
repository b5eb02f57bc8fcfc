//! Average the weights of networks of one shape: a "model soup" (Wortsman et al., 2022).
//!
//! ```text
//! cargo run --release --example average_networks -- --out runs/driving-soup/driving.safetensors \
//!     runs/drv-D3-wide-ft/driving.safetensors runs/drv-D4r-150/driving.safetensors
//! ```
//!
//! Networks fine-tuned from one parent stay in one basin of the loss, and the element-wise mean
//! of their weights is often better than each of them: for the driving network the greedy
//! policy's rare stalls (a herder hovering just outside the repulsion range behind a far target,
//! where the 25 Q-values differ by < 1 in ≈ 3000) come from approximation noise that the mean
//! cancels. Unrelated networks (different initialisations) do not average into anything useful.
//! Validate the result (`validate --driver FILE`) on a seed apart from the ones you report.
//!
//! Writes `--out` (safetensors, `net.0`, `net.2`, … names) and a JSON sidecar beside it
//! (`<out stem>.json`: command, commit, the inputs, their own sidecars — `run.json` in the
//! input's folder, or `<input stem>.json` beside it, each once — and wall time); with `--ship-to DIR` both
//! again as `DIR/<name>.safetensors` + `DIR/<name>.json`.
fn main() {
    shepherd_rl::cli::main(shepherd_rl::training::average::cli_main);
}
