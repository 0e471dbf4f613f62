//! Standard output that ends quietly on a closed pipe.
//!
//! `commnet eval RUN | head -1` closes the pipe after one line; Rust's `println!` then panics
//! (exit 101). Unix tools end quietly instead, and so does every command here: the commands
//! print through [`outln!`], which exits with status 0 once nobody reads any more. Training
//! prints through [`try_line`] and stops cleanly instead (checkpoint saved), since killing it
//! mid-epoch would lose the epoch's progress.

use std::fmt;
use std::io::{self, Write};

/// Writes one line to stdout; `false` if the reader has gone (closed pipe). Other write errors
/// are ignored, as `println!` would panic on them too and the output is informational.
pub fn try_line(args: fmt::Arguments<'_>) -> bool {
    let mut o = io::stdout().lock();
    let res = o
        .write_fmt(args)
        .and_then(|()| o.write_all(b"\n"))
        .and_then(|()| o.flush());
    !matches!(res, Err(e) if e.kind() == io::ErrorKind::BrokenPipe)
}

/// Writes text to stdout as is; exits quietly (status 0) on a closed pipe.
pub fn text(s: &str) {
    let mut o = io::stdout().lock();
    if let Err(e) = o.write_all(s.as_bytes()).and_then(|()| o.flush())
        && e.kind() == io::ErrorKind::BrokenPipe
    {
        std::process::exit(0);
    }
}

/// Writes one line to stdout; exits quietly (status 0) on a closed pipe.
pub fn line(args: fmt::Arguments<'_>) {
    if !try_line(args) {
        std::process::exit(0);
    }
}

/// `println!` that ends the program quietly on a closed pipe.
macro_rules! outln {
    ($($t:tt)*) => {
        $crate::cli::out::line(format_args!($($t)*))
    };
}
