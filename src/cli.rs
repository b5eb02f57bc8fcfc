//! How the examples end on an error: one line with the error and its causes, exit code 1, never a
//! backtrace (whatever `RUST_BACKTRACE` says).

/// The error and its cause chain as one line: `error: <e>: <cause>: <cause>…`.
///
/// ```
/// use anyhow::Context;
/// let e = std::fs::read("/nonexistent/net.safetensors")
///     .context("loading network '/nonexistent/net.safetensors'")
///     .unwrap_err();
/// let line = shepherd_rl::cli::error_line(&e);
/// assert!(line.starts_with("error: loading network '/nonexistent/net.safetensors': "));
/// assert!(!line.contains('\n') && !line.contains("backtrace"));
/// ```
pub fn error_line(e: &anyhow::Error) -> String {
    let mut line = format!("error: {e}");
    for cause in e.chain().skip(1) {
        line += &format!(": {cause}");
    }
    line.replace('\n', " ")
}

/// Runs an example's body: on an error prints [`error_line`] to standard error and exits with 1.
pub fn exit_on_error(result: anyhow::Result<()>) {
    if let Err(e) = result {
        eprintln!("{}", error_line(&e));
        std::process::exit(1);
    }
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
