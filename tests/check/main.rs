//! The capture check, in one test binary: on synthetic captures made right and wrong on purpose
//! (`agreement`), and `recmv check` as a user runs it (`cli`).

mod agreement;
mod cli;
