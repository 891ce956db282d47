//! The measuring subcommands (`bench bench-retrieval`, `bench bench-train`,
//! `bench bench-bioslam`: each builds random inputs at the default sizes, times one phase
//! and prints what it measured; `bench bench-memory`: the peak RSS of each learned method
//! of a protocol, each cell alone in a child process). Criterion benchmarks live in
//! `benches/`.
pub mod bioslam;
pub mod gpl;
pub mod memory;
pub mod retrieval;
