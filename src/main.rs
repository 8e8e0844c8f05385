fn main() {
    std::process::exit(homogenizer::cli::main());
}
