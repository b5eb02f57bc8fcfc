//! Train the cooperative target-selection network: two herders, five targets, n̂ = 2, m̂ = 5
//! (paper §"Multiple herders, multiple targets scenario"), with parameter sharing — both herders
//! query one network and push their transitions, with the global reward, into one replay buffer.
//! The input is 2(n̂ + m̂) = 14 values.
//!
//! ```text
//! cargo run --release --example train_cooperative -- --driver runs/driving/driving.safetensors --out runs/cooperative
//! ```
//!
//! Same knobs and defaults as `train_selection` (the paper uses the 1h5t column for this
//! scenario too, with E = 10,000), preset to `--herders 2 --episodes 10000 --name cooperative`.
fn main() {
    shepherd_rl::cli::main(run);
}

fn run() -> anyhow::Result<()> {
    shepherd_rl::training::cli_main(&[
        "--herders",
        "2",
        "--episodes",
        "10000",
        "--name",
        "cooperative",
        "--out",
        "runs/cooperative",
    ])
}
