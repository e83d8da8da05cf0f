//! The `camreg` command line: a thin layer over the library. Exit codes: 0 ok, 1 the result
//! failed its acceptance (e.g. a registration whose verdict is not ok), 2 error.

#![deny(clippy::unwrap_used, clippy::expect_used)]

mod cli;

use clap::Parser;

fn main() {
    // a closed pipe (`camreg ct info x | head`) ends the program quietly, as it does other
    // command-line tools, instead of panicking on the next print
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of one signal before any thread is started.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let args = cli::Cli::parse();
    cli::init_logging(&args.global);
    let code = match cli::run(args) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e}");
            for cause in e.chain().skip(1) {
                eprintln!("  caused by: {cause}");
            }
            2
        }
    };
    std::process::exit(code);
}
