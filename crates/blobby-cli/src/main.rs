//! The `blobby` command-line tool; all the work is in the library crate `blobby_cli`.

fn main() {
    std::process::exit(blobby_cli::main_with_args(std::env::args_os()));
}
