//! How the examples end on an error: one line with the error and its causes, exit code 1, never a
//! backtrace (whatever `RUST_BACKTRACE` says); and when a reader closes their standard output
//! early (`… | head`), silently, like any Unix tool ([`main`]).

/// The error and its cause chain as one line: `error: <e>: <cause>: <cause>…`. A cause that
/// the line already ends with (an error whose message includes its own source, as many
/// libraries' do) is not repeated.
///
/// ```
/// use anyhow::Context;
/// let e = std::fs::read("/nonexistent/net.safetensors")
///     .context("loading network '/nonexistent/net.safetensors'")
///     .unwrap_err();
/// let line = shepherd_rl::cli::error_line(&e);
/// assert!(line.starts_with("error: loading network '/nonexistent/net.safetensors': "));
/// assert!(!line.contains('\n') && !line.contains("backtrace"));
/// // plain-mlp's I/O error names its source in its message: said once.
/// let e = anyhow::Error::from(
///     shepherd_rl::mlp::PlainMlp::from_safetensors_file("/nonexistent/net.safetensors").unwrap_err(),
/// );
/// let line = shepherd_rl::cli::error_line(&e);
/// assert_eq!(line.matches("No such file").count(), 1, "{line}");
/// ```
pub fn error_line(e: &anyhow::Error) -> String {
    let mut line = format!("error: {e}");
    for cause in e.chain().skip(1) {
        let cause = cause.to_string();
        if !line.ends_with(&cause) {
            line += &format!(": {cause}");
        }
    }
    line.replace('\n', " ")
}

/// An example's `main`: restores the default action of `SIGPIPE` (see
/// [`die_quietly_on_closed_stdout`]), runs `body`, and on an error prints [`error_line`] to
/// standard error and exits with 1.
///
/// ```no_run
/// fn run() -> anyhow::Result<()> {
///     println!("a result line");
///     Ok(())
/// }
/// fn main() {
///     shepherd_rl::cli::main(run);
/// }
/// ```
pub fn main(body: impl FnOnce() -> anyhow::Result<()>) {
    die_quietly_on_closed_stdout();
    exit_on_error(body());
}

/// Makes a write to a closed pipe end the process silently, as it does for `cat` or `grep`,
/// instead of panicking with "failed printing to stdout: Broken pipe" (and a backtrace under
/// `RUST_BACKTRACE`) when a reader such as `head` stops early.
///
/// The Rust runtime ignores `SIGPIPE`, so such a write returns `EPIPE` and `println!` panics;
/// this restores the signal's default action. On Unix only (elsewhere it does nothing). The
/// process then exits by the signal (status 141 in a shell) at the write that finds the pipe
/// closed, and what it had not yet done is not done: the examples write their result files
/// before printing their results for that reason. Each file is written to a temporary file and
/// renamed, so a run that ends this way, like any kill, never leaves a partial one.
pub fn die_quietly_on_closed_stdout() {
    #[cfg(unix)]
    // SAFETY: `signal` with `SIG_DFL` only sets the disposition of SIGPIPE; no handler runs
    // Rust code. Called at the start of `main`, before any thread that could race on it.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

/// Runs an example's body: on an error prints [`error_line`] to standard error and exits with 1.
/// [`main`] calls this after [`die_quietly_on_closed_stdout`].
pub fn exit_on_error(result: anyhow::Result<()>) {
    if let Err(e) = result {
        eprintln!("{}", error_line(&e));
        std::process::exit(1);
    }
}

/// Makes `dir` ready for a run's outputs: creates it (and its parents) if missing. A directory
/// that exists and holds anything is refused, naming one of its entries, unless `force` (then
/// its files are overwritten as the run writes them), so that a rerun into the same `--out` never
/// silently truncates an earlier run's `episodes.csv` or replaces its best network.
///
/// ```
/// use shepherd_rl::cli::prepare_out_dir;
/// let dir = std::env::temp_dir().join(format!("shepherd-rl-out-doc-{}", std::process::id()));
/// std::fs::remove_dir_all(&dir).ok();
/// prepare_out_dir(&dir, false).unwrap(); // created
/// prepare_out_dir(&dir, false).unwrap(); // empty: fine
/// std::fs::write(dir.join("episodes.csv"), "episode\n").unwrap();
/// let e = prepare_out_dir(&dir, false).unwrap_err().to_string();
/// assert!(e.contains("not empty") && e.contains("episodes.csv") && e.contains("--force"), "{e}");
/// prepare_out_dir(&dir, true).unwrap(); // --force
/// std::fs::remove_dir_all(&dir).ok();
/// ```
pub fn prepare_out_dir(dir: &std::path::Path, force: bool) -> anyhow::Result<()> {
    use anyhow::Context;
    match std::fs::read_dir(dir) {
        Ok(mut entries) => {
            if let Some(first) = entries.next() {
                let first = first
                    .with_context(|| format!("reading {}", dir.display()))?
                    .file_name();
                if !force {
                    anyhow::bail!(
                        "--out {} is not empty (it holds {}{}); this run would overwrite its files: \
                         choose a new directory, or pass --force to overwrite",
                        dir.display(),
                        first.to_string_lossy(),
                        if entries.next().is_some() {
                            " and more"
                        } else {
                            ""
                        }
                    );
                }
            }
            Ok(())
        }
        Err(_) if dir.exists() => anyhow::bail!("--out {} is not a directory", dir.display()),
        Err(_) => std::fs::create_dir_all(dir)
            .with_context(|| format!("creating --out {}", dir.display())),
    }
}

/// Runs `run` with `dir` prepared by [`prepare_out_dir`]; if `run` fails and `dir` did not
/// exist before and is still empty (e.g. a flag refused before anything was written), `dir`
/// is removed again, so a refused command leaves no empty `--out` behind.
///
/// ```
/// use shepherd_rl::cli::with_out_dir;
/// let dir = std::env::temp_dir().join(format!("shepherd-rl-with-out-{}", std::process::id()));
/// std::fs::remove_dir_all(&dir).ok();
/// let r: anyhow::Result<()> = with_out_dir(&dir, false, || anyhow::bail!("refused"));
/// assert!(r.is_err() && !dir.exists());
/// with_out_dir(&dir, false, || Ok(std::fs::write(dir.join("a"), "1")?)).unwrap();
/// assert!(dir.join("a").exists());
/// std::fs::remove_dir_all(&dir).ok();
/// ```
pub fn with_out_dir<T>(
    dir: &std::path::Path,
    force: bool,
    run: impl FnOnce() -> anyhow::Result<T>,
) -> anyhow::Result<T> {
    let created = !dir.exists();
    prepare_out_dir(dir, force)?;
    let result = run();
    if result.is_err() && created {
        // Removes nothing but an empty directory: a run that wrote a file keeps it.
        std::fs::remove_dir(dir).ok();
    }
    result
}

/// A number for a summary line with `decimals` digits, or "–" when there is nothing to report
/// (NaN, e.g. the mean settling time of a run without a success).
///
/// ```
/// use shepherd_rl::cli::num;
/// assert_eq!(num(1970.4, 0), "1970");
/// assert_eq!(num(f64::NAN, 0), "–");
/// ```
pub fn num(x: f64, decimals: usize) -> String {
    if x.is_nan() {
        "–".into()
    } else {
        format!("{x:.decimals$}")
    }
}

/// The value of the examples' `--engine` flag: `exact` (the default, the reference bits), `fast`
/// or `batch` (see [`crate::sim::Engine`]).
///
/// ```
/// use shepherd_rl::sim::Engine;
/// assert_eq!(shepherd_rl::cli::parse_engine("batch").unwrap(), Engine::Batch);
/// assert!(shepherd_rl::cli::parse_engine("Fast").is_err());
/// ```
pub fn parse_engine(name: &str) -> anyhow::Result<crate::sim::Engine> {
    use crate::sim::Engine;
    Ok(match name {
        "exact" => Engine::Exact,
        "fast" => Engine::Fast,
        "batch" => Engine::Batch,
        other => {
            anyhow::bail!("--engine: unknown engine '{other}' (expected exact, fast or batch)")
        }
    })
}
