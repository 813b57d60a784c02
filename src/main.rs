//! The `momad` binary: a thin shell around `momad_trainer::cli`.

fn main() -> std::process::ExitCode {
    momad_trainer::cli::main()
}
