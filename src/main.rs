//! The `recmv` command line: reconstruction, templates, and (later) the service and the demo.

use clap::Parser;

#[derive(Parser)]
#[command(name = "recmv", version, about = "Dynamic 3D garments from a monocular video")]
struct Cli {}

fn main() {
    Cli::parse();
}
