//! The `vtrn` binary: a thin shell over [`vtrn::cli`].
fn main() -> std::process::ExitCode {
    vtrn::cli::main()
}
