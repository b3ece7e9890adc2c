//! The `rigor` command line; see `rigor --help`.

fn main() -> std::process::ExitCode {
    rigor::cli::main()
}
