//! What a scene is, without physics: URDF assets (generated and loaded with
//! urdf-rs), the arm's kinematics, poses and pose dictionaries, the scene model
//! of a job file's `[scene]` section, and the classifier from geometry to
//! symbolic state. The simulator (`leap-sim`) moves these; the coordinator
//! checks a job's scene with them and links no physics engine.

pub mod assets;
pub mod check;
pub mod classify;
pub mod kinematics;
pub mod model;
pub mod pose;
pub mod surface;
pub mod symmetry;
