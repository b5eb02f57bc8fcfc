//! The examples end quietly when their standard output is a pipe that the reader has closed
//! (`validate … | head -1`): no "failed printing to stdout" panic and no backtrace, the process
//! ends by `SIGPIPE` as `cat` or `grep` would (`shepherd_rl::cli::main`); and since that ends
//! the process at its first line, the examples write their files before printing their results
//! (checked here for validate, herdability and plot_outside).
//!
//! Runs the example binaries that `cargo test` builds beside this test (target/<profile>/examples).

use std::path::PathBuf;
use std::process::{Command, Stdio};

/// target/<profile>/examples/<name>, next to this test's own target/<profile>/deps/.
fn example(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test binary path");
    let profile_dir = exe
        .parent()
        .and_then(|d| d.parent())
        .expect("target/<profile>");
    let path = profile_dir.join("examples").join(name);
    assert!(
        path.exists(),
        "{} is missing: run the whole test suite (`cargo test`, which builds the examples) or \
         `cargo build --examples` with this profile first",
        path.display()
    );
    path
}

#[cfg(unix)]
#[test]
fn a_closed_stdout_ends_an_example_by_sigpipe_without_a_panic() {
    let json =
        std::env::temp_dir().join(format!("shepherd-rl-cli-pipe-{}.json", std::process::id()));
    std::fs::remove_file(&json).ok();
    let mut cmd = Command::new(example("validate"));
    cmd.args([
        "--scenario",
        "1h1t",
        "--episodes",
        "2",
        "--threads",
        "1",
        "--json",
    ])
    .arg(&json);
    run_with_closed_stdout(cmd);
    // The result file is written before the summary line meets the closed pipe.
    let written = std::fs::read_to_string(&json).expect("validate --json written before printing");
    std::fs::remove_file(&json).ok();
    assert!(written.contains("\"success_rate\""), "{written}");
}

#[test]
fn a_readable_stdout_still_gets_every_line() {
    let out = Command::new(example("validate"))
        .args(["--scenario", "1h1t", "--episodes", "2", "--threads", "1"])
        .output()
        .expect("running validate");
    assert!(
        out.status.success(),
        "{:?}: {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("success"), "stdout: {stdout}");
}

#[test]
fn every_example_starts_through_cli_main() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("examples");
    let mut checked = 0;
    for entry in std::fs::read_dir(&dir).expect("examples/") {
        let path = entry.expect("entry").path();
        if path.extension().is_some_and(|e| e == "rs") {
            let src = std::fs::read_to_string(&path).expect("example source");
            assert!(
                src.contains("shepherd_rl::cli::main("),
                "{}: its main should be `shepherd_rl::cli::main(run)`, so that a closed stdout \
                 ends it quietly and an error prints one line",
                path.display()
            );
            checked += 1;
        }
    }
    assert!(
        checked >= 16,
        "found only {checked} examples in {}",
        dir.display()
    );
}

/// Runs `cmd` with its stdout a pipe whose reader end is already closed, so that its first line
/// of results meets a closed pipe whatever the timing; asserts that it ended by SIGPIPE, without
/// a panic, a "Broken pipe" message or a backtrace.
#[cfg(unix)]
fn run_with_closed_stdout(mut cmd: Command) {
    use std::os::unix::process::ExitStatusExt;
    let (reader, writer) = std::io::pipe().expect("pipe");
    drop(reader);
    let out = cmd
        .env("RUST_BACKTRACE", "1")
        .stdout(Stdio::from(writer))
        .stderr(Stdio::piped())
        .output()
        .expect("running the example");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !stderr.contains("panicked")
            && !stderr.contains("Broken pipe")
            && !stderr.contains("backtrace"),
        "stderr: {stderr}"
    );
    // SIGPIPE is signal 13 on Linux, macOS and the BSDs.
    assert_eq!(
        out.status.signal(),
        Some(13),
        "status {:?}, stderr: {stderr}",
        out.status
    );
}

/// A fresh, empty directory under the system's temporary directory.
#[cfg(unix)]
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("shepherd-rl-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).expect("scratch directory");
    dir
}

#[cfg(unix)]
#[test]
fn herdability_writes_every_file_before_printing() {
    let out = scratch("cli-pipe-herdability");
    let mut cmd = Command::new(example("herdability"));
    cmd.args([
        "--policies",
        "p2p",
        "--herders",
        "1",
        "--targets",
        "1",
        "--episodes",
        "1",
        "--horizon",
        "300",
        "--threads",
        "1",
        "--out",
    ])
    .arg(&out);
    run_with_closed_stdout(cmd);
    let mut expected = vec![
        "shard-1-of-1.json",
        "herdability.json",
        "herdability.csv",
        "min_herders.csv",
        "run.json",
    ];
    if shepherd_rl::plot::font_registered() {
        expected.extend(["success_p2p.svg", "tau_p2p.png", "min_herders.svg"]);
    }
    for f in expected {
        assert!(
            out.join(f).is_file(),
            "{f} not written under a closed stdout"
        );
    }
    std::fs::remove_dir_all(&out).ok();
}

#[cfg(unix)]
#[test]
fn plot_outside_writes_its_figure_before_printing() {
    if !shepherd_rl::plot::font_registered() {
        eprintln!("no TrueType font: plot_outside cannot draw, test skipped");
        return;
    }
    let dir = scratch("cli-pipe-plot-outside");
    let csv = dir.join("outside.csv");
    std::fs::write(
        &csv,
        "episode,step,outside,mean_excess\n0,0,5,1.5\n0,100,2,0.5\n0,200,0,0\n",
    )
    .expect("writing the CSV");
    let mut cmd = Command::new(example("plot_outside"));
    cmd.arg("--out")
        .arg(dir.join("fig"))
        .arg(format!("run={}", csv.display()));
    run_with_closed_stdout(cmd);
    for f in ["fig.svg", "fig.png"] {
        assert!(
            dir.join(f).is_file(),
            "{f} not written under a closed stdout"
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}
