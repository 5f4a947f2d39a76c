//! The FMI 2.0 C ABI glue: the exported `fmi2*` functions and the per-instance bookkeeping
//! behind them. No physics here: the model is reached only through [`crate::model::Model`]
//! and the generated variable table.

pub mod exports;
pub mod fmu_state;
mod fmu_state_calls;
pub mod instance;
pub mod logger;
pub mod resource;
pub mod state_machine;
pub mod status;
