//! Provenance of a run: the command line, the git commit, the time — written into JSON sidecars.

use serde::{Deserialize, Serialize};

/// Where a result came from.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Provenance {
    /// The command as invoked (program and arguments).
    pub command: String,
    /// `git rev-parse HEAD` of the working tree, with `-dirty` if it has uncommitted changes.
    pub commit: String,
    /// Seconds since the Unix epoch when the record was made.
    pub unix_time: u64,
    /// `std::env::consts::ARCH`/`OS` and the number of logical CPUs.
    pub machine: String,
}

impl Provenance {
    /// Captures the current process's command line and repository state.
    pub fn capture() -> Self {
        let command = std::env::args().collect::<Vec<_>>().join(" ");
        Provenance {
            command,
            commit: git_commit(),
            unix_time: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_secs())
                .unwrap_or(0),
            machine: format!(
                "{}-{}, {} logical CPUs",
                std::env::consts::ARCH,
                std::env::consts::OS,
                std::thread::available_parallelism()
                    .map(|n| n.get())
                    .unwrap_or(1)
            ),
        }
    }
}

/// The git commit of the current directory's repository (`unknown` outside one).
pub fn git_commit() -> String {
    let run = |args: &[&str]| {
        std::process::Command::new("git")
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    match run(&["rev-parse", "HEAD"]) {
        Some(c) => {
            let dirty = run(&["status", "--porcelain", "--untracked-files=no"])
                .is_some_and(|s| !s.is_empty());
            if dirty { format!("{c}-dirty") } else { c }
        }
        None => "unknown".into(),
    }
}
