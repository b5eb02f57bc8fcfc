//! Keep the driving network with the fewest 1h1t failures among candidates.
//!
//! ```text
//! cargo run --release --example select_driver -- --out runs/all/driving/driving.safetensors \
//!     runs/all/driving-mid/driving.safetensors runs/all/driving-late/driving.safetensors
//! ```
//!
//! Each candidate plays `--episodes` (10,000) 1h1t episodes of `--seed` (2,000,000, apart from
//! the validation seeds 0–99 and the trainers' evaluation seed); the one with the fewest
//! failures is copied to `--out`, ties going to the lower mean settling time. The model flags
//! (`--sigma`, …) are those of `validate`. Writes `<out stem>.json` beside it: every
//! candidate's evaluation and the chosen one's own sidecar.
fn main() {
    shepherd_rl::cli::main(shepherd_rl::training::select::cli_main);
}
