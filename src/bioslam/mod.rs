//! BioSLAM (paper §IV–V). So far: the bio-inspired lifelong memory (`memory`: traces,
//! static memory with consolidation and forgetting, dynamic memory with refresh and
//! replay) and the rewards R_ex, R_in (`rewards`). The `bioslam` learner that trains the GPL network with replay is not built
//! yet (issue 5).
pub mod memory;
pub mod rewards;
