//! `eventpoint`: the command-line entry point.

// `!(x > limit)` is how the code rejects NaN together with small values; the
// `partial_cmp` spelling clippy suggests reads worse.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

mod cli;

fn main() -> std::process::ExitCode {
    cli::run()
}
