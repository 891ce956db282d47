//! The timing subcommands (`bench bench-retrieval`, `bench bench-train`,
//! `bench bench-bioslam`): each builds random inputs at the default sizes, times one
//! phase and prints what it measured. Criterion benchmarks live in `benches/`.
pub mod bioslam;
pub mod gpl;
pub mod retrieval;
