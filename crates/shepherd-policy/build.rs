//! Tells `src/pretrained.rs` which shipped networks exist in `pretrained/` (`cfg(pretrained_<name>)`),
//! so a network that has not been trained and committed yet is reported as missing at run time.
//! This crate links no libtorch: rollouts use plain-Rust inference (the `plain-mlp` crate).
fn main() {
    let dir =
        std::path::Path::new(&std::env::var("CARGO_MANIFEST_DIR").unwrap()).join("pretrained");
    println!("cargo:rerun-if-changed={}", dir.display());
    for name in [
        "driving",
        "selection",
        "cooperative",
        "large_scale",
        "multiscale",
    ] {
        println!("cargo::rustc-check-cfg=cfg(pretrained_{name})");
        let weights = dir.join(format!("{name}.safetensors"));
        let sidecar = dir.join(format!("{name}.json"));
        println!("cargo:rerun-if-changed={}", weights.display());
        println!("cargo:rerun-if-changed={}", sidecar.display());
        if weights.exists() && sidecar.exists() {
            println!("cargo:rustc-cfg=pretrained_{name}");
        }
    }
}
