fn main() -> std::process::ExitCode {
    meshdeploy::cli::main()
}
