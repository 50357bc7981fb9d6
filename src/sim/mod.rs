//! The simulation core: a rapier world of ball particles and kinematic fixtures, stepped with
//! exact per-pair contact properties, rolling resistance, injection and a stability guard.
pub mod engine;
pub mod guard;
pub mod inject;
pub mod mapping;
pub mod rolling;
pub mod settings;
pub mod snapshot;
pub mod world;

pub use engine::EngineSpec;
pub use guard::GuardSettings;
pub use inject::{Injector, Region, Stop};
pub use mapping::ContactMapping;
pub use rapier3d::math::{Pose, Rotation, Vector};
pub use settings::SimSettings;
pub use world::{FixtureId, Grain, ParticleId, ParticleState, StepTimings, World};
