fn main() {
    std::process::exit(meltpoint::cli::main());
}
