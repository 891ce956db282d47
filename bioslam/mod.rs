//! BioSLAM (paper §IV–V): the bio-inspired lifelong memory (`memory`: traces, static
//! memory with consolidation and forgetting, dynamic memory with refresh and replay), the
//! rewards R_ex, R_in (`rewards`) and the `bioslam` learner that trains the GPL network
//! with generative replay from that memory (`learner`).
pub mod learner;
pub mod memory;
pub mod params;
pub mod rewards;
