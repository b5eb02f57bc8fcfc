//! The selection trainer's `--init` and `--obs-scale`: a network loaded with `--init` and exported
//! without any gradient step is the same network (the input scale is folded out and back in).
use clap::Parser;
use shepherd_rl::env::plain_mlp::PlainMlp;
use shepherd_rl::training::{SelectionArgs, safetensors_bytes, train_selection};

fn run(dir: &std::path::Path, init: &std::path::Path, obs_scale: &str) -> PlainMlp {
    let args = SelectionArgs::parse_from([
        "train_selection",
        "--herders",
        "2",
        "--episodes",
        "1",
        "--horizon",
        "200",
        "--nw",
        "20",
        "--learning-starts",
        "50000",
        "--eval-every",
        "0",
        "--robust-training",
        "0.1",
        "--obs-scale",
        obs_scale,
        "--init",
        init.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
    ]);
    let driver = PlainMlp::seeded_uniform(&[6, 128, 64, 25], 3).unwrap();
    let run = train_selection(&args, driver).unwrap();
    PlainMlp::from_safetensors_file(&run.files[0]).unwrap()
}

#[test]
fn init_then_export_without_training_returns_the_same_network() {
    let tmp = std::env::temp_dir().join(format!("shepherd-rl-init-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    let init = PlainMlp::seeded_uniform(&[14, 512, 256, 5], 11).unwrap();
    let init_path = tmp.join("init.safetensors");
    std::fs::write(&init_path, safetensors_bytes(&init).unwrap()).unwrap();

    // Scale 1: loaded and written back bit for bit.
    assert_eq!(run(&tmp.join("raw"), &init_path, "1"), init);
    // Scale 0.02: unfolded on load, folded on export — the same function up to rounding.
    let scaled = run(&tmp.join("scaled"), &init_path, "0.02");
    let x: Vec<f32> = (0..14).map(|i| (i as f32 - 7.0) * 6.5).collect();
    let (a, b) = (scaled.forward(&x).unwrap(), init.forward(&x).unwrap());
    for (p, q) in a.iter().zip(&b) {
        assert!((p - q).abs() <= 1e-4 * q.abs().max(1.0), "{a:?} vs {b:?}");
    }
    std::fs::remove_dir_all(&tmp).ok();
}
