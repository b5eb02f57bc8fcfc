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
    /// The program that made the record, and whether it is older than `commit`: `commit` is the
    /// working tree's at run time, which need not be what the program was built from (a binary
    /// kept running, or copied, while commits land; a resumed run across sessions). Absent in
    /// records written before session 18.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub executable: Option<Executable>,
}

/// The running program, for [`Provenance::executable`].
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Eq)]
pub struct Executable {
    /// Its path (`std::env::current_exe`).
    pub path: String,
    /// Its modification time, seconds since the Unix epoch (when it was linked or copied).
    pub modified_unix: u64,
    /// `true` if it was modified before the `commit` was made (committer time): then it was
    /// built from that commit's tree only if the commits between changed no code, so `commit`
    /// alone does not say which source made the record. `None` when either time is unknown.
    pub older_than_commit: Option<bool>,
}

impl Provenance {
    /// Captures the current process's command line and repository state.
    pub fn capture() -> Self {
        let command = std::env::args().collect::<Vec<_>>().join(" ");
        Provenance {
            command,
            executable: executable(),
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

/// `git ARGS` in the current directory, its trimmed output if it succeeded.
fn git(args: &[&str]) -> Option<String> {
    std::process::Command::new("git")
        .args(args)
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
}

/// The running program's path and modification time, compared with `HEAD`'s committer time.
fn executable() -> Option<Executable> {
    let path = std::env::current_exe().ok()?;
    let modified_unix = std::fs::metadata(&path)
        .and_then(|m| m.modified())
        .ok()?
        .duration_since(std::time::UNIX_EPOCH)
        .ok()?
        .as_secs();
    let committed: Option<u64> =
        git(&["log", "-1", "--format=%ct", "HEAD"]).and_then(|t| t.parse().ok());
    Some(Executable {
        path: path.display().to_string(),
        modified_unix,
        older_than_commit: committed.map(|c| modified_unix < c),
    })
}

/// The git commit of the current directory's repository (`unknown` outside one).
pub fn git_commit() -> String {
    match git(&["rev-parse", "HEAD"]) {
        Some(c) => {
            let dirty = git(&["status", "--porcelain", "--untracked-files=no"])
                .is_some_and(|s| !s.is_empty());
            if dirty { format!("{c}-dirty") } else { c }
        }
        None => "unknown".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_from_before_the_executable_field_still_read() {
        let old = r#"{"command":"train_all --out runs/a","commit":"b1624e0","unix_time":1,
                      "machine":"x86_64-linux, 2 logical CPUs"}"#;
        let p: Provenance = serde_json::from_str(old).unwrap();
        assert_eq!(p.executable, None);
        assert!(!serde_json::to_string(&p).unwrap().contains("executable"));
    }

    #[test]
    fn the_record_names_the_running_program() {
        let p = Provenance::capture();
        let e = p
            .executable
            .clone()
            .expect("a test binary has a path and a time");
        let me = std::env::current_exe().unwrap();
        assert_eq!(e.path, me.display().to_string());
        assert!(e.modified_unix > 0);
        // Round trip.
        let back: Provenance = serde_json::from_str(&serde_json::to_string(&p).unwrap()).unwrap();
        assert_eq!(back.executable, Some(e));
    }
}
