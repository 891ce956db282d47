//! The built-in synthetic worlds (docs/synthetic.md): scenes of primitives, a LiDAR simulated
//! through the shared spherical projection, camera panoramas under day and night lighting.
pub mod cache;
pub mod city;
pub mod dataset;
pub mod preview;
pub mod scene;
pub mod sensors;
pub mod world;
