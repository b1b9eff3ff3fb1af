//! Pieces of the `recmv` command line that are more than argument handling.
//! `progress`: stage progress bars on a terminal, plain log lines elsewhere.

pub mod progress;
