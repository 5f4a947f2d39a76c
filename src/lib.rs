//! halfcar-fmu: an FMI 2.0 FMU (Model Exchange and Co-Simulation) of a 4-DOF half-car with a
//! passive, semi-active or self-tuning preview-LQR suspension.

pub mod fmi2;
pub mod model;
pub mod number;
pub mod variables;
