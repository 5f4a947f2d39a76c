//! FMU states: fmi2GetFMUstate saves a heap copy of the model and of the glue's bookkeeping
//! behind the opaque `fmi2FMUstate` pointer, fmi2SetFMUstate restores it, fmi2FreeFMUstate
//! drops it, and the three serialisation functions turn a state into bytes and back. They work
//! only where modelDescription.xml declares canGetAndSetFMUstate / canSerializeFMUstate="true"
//! for the instance's interface, so the binary never promises more than the XML.
//!
//! Serialized bytes, little-endian:
//!
//! | bytes | what |
//! |---|---|
//! | 8 | magic `HCARFMU2` |
//! | 4 | format version ([`FORMAT_VERSION`]) |
//! | 4 + n | GUID of the FMU that wrote them (length, UTF-8) |
//! | 8 | payload length p |
//! | p | payload: interface, state-machine state, start time, stop time, time, then the model's own bytes ([`Model::save`]) |
//! | 8 | FNV-1a 64 of everything before it |
//!
//! fmi2DeSerializeFMUstate checks them in that order and names the first that is wrong.
//!
//! The instance owns every state it hands out, in a registry (`Instance::fmu_states`); the
//! host's `fmi2FMUstate` is only ever compared with the registry's addresses, never read
//! through, so a freed, foreign or forged pointer is a logged fmi2Error, not a read of memory
//! that is not ours. The fmi2*FMUstate calls on the instance are in `fmu_state_calls`; this
//! module knows nothing of the instance, so the dependency runs one way.

use super::state_machine::{Interface, State};
use crate::model::Model;
use crate::model::car_model::snapshot::{self, Reader, put_f64, put_str, put_u8, put_u32, put_u64};
use crate::variables::{
    CO_SIMULATION_CAPABILITIES, Capabilities, GUID, MODEL_EXCHANGE_CAPABILITIES,
};

/// First bytes of every serialized FMU state of this FMU.
pub const SERIAL_MAGIC: [u8; 8] = *b"HCARFMU2";
/// Version of the serialized layout; bumped whenever it changes.
pub const FORMAT_VERSION: u32 = 5;

/// State-machine states by their serialized code (the index).
pub(super) const STATES: [State; 8] = [
    State::Instantiated,
    State::InitializationMode,
    State::EventMode,
    State::ContinuousTimeMode,
    State::StepComplete,
    State::Terminated,
    State::Error,
    State::Fatal,
];

/// What fmi2GetFMUstate saves: everything that fmi2SetFMUstate needs to continue from there.
#[derive(Debug)]
pub struct FmuState<M: Model> {
    pub(super) interface: Interface,
    pub(super) state: State,
    pub(super) model: M,
    pub(super) start_time: f64,
    pub(super) stop_time: Option<f64>,
    pub(super) time: f64,
}

impl<M: Model> FmuState<M> {
    /// The serialized form (see the module doc).
    pub(super) fn to_bytes(&self) -> Vec<u8> {
        let mut payload = Vec::new();
        put_u8(
            &mut payload,
            u8::from(self.interface == Interface::CoSimulation),
        );
        let code = STATES.iter().position(|&s| s == self.state).unwrap_or(0);
        put_u8(&mut payload, u8::try_from(code).unwrap_or(0));
        put_f64(&mut payload, self.start_time);
        put_u8(&mut payload, u8::from(self.stop_time.is_some()));
        put_f64(&mut payload, self.stop_time.unwrap_or(0.0));
        put_f64(&mut payload, self.time);
        self.model.save(&mut payload);
        let mut out = Vec::with_capacity(payload.len() + GUID.len() + 40);
        out.extend_from_slice(&SERIAL_MAGIC);
        put_u32(&mut out, FORMAT_VERSION);
        put_str(&mut out, GUID);
        put_u64(&mut out, payload.len() as u64);
        out.extend_from_slice(&payload);
        let sum = snapshot::fnv1a64(&out);
        put_u64(&mut out, sum);
        out
    }
}

/// Checks the header and checksum of serialized bytes and returns the payload.
pub(super) fn payload_of(bytes: &[u8]) -> Result<&[u8], String> {
    let mut r = Reader::new(bytes);
    let magic = r.take(SERIAL_MAGIC.len(), "the magic number")?;
    if magic != SERIAL_MAGIC {
        return Err(format!(
            "wrong magic number {magic:02x?}: not a serialized FMU state of HalfCarSuspension"
        ));
    }
    let version = r.u32("the format version")?;
    if version != FORMAT_VERSION {
        return Err(format!(
            "format version {version}, this FMU reads version {FORMAT_VERSION}"
        ));
    }
    let n = r.u32("the GUID")?;
    let guid = r.take(usize::try_from(n).unwrap_or(usize::MAX), "the GUID")?;
    if guid != GUID.as_bytes() {
        return Err(format!(
            "GUID mismatch: saved by the FMU with GUID {}, this FMU is {GUID}",
            String::from_utf8_lossy(guid)
        ));
    }
    let length = r.u64("the payload length")?;
    let expected = usize::try_from(length)
        .ok()
        .and_then(|p| p.checked_add(r.position() + 8));
    if expected != Some(bytes.len()) {
        return Err(format!(
            "length mismatch: the header announces a {length}-byte payload, {} bytes in all, \
             but size is {}",
            expected.map_or("more than addressable".into(), |e| e.to_string()),
            bytes.len()
        ));
    }
    let payload = r.take(bytes.len() - r.position() - 8, "the payload")?;
    let covered = r.position();
    let stored = r.u64("the checksum")?;
    let computed = bytes.get(..covered).map(snapshot::fnv1a64);
    if computed != Some(stored) {
        return Err(format!(
            "checksum mismatch (stored {stored:016x}, computed {:016x}): the bytes are corrupted",
            computed.unwrap_or(0)
        ));
    }
    Ok(payload)
}

/// The capability flags modelDescription.xml declares for `interface` (build-time constants).
pub fn capabilities(interface: Interface) -> &'static Capabilities {
    match interface {
        Interface::ModelExchange => &MODEL_EXCHANGE_CAPABILITIES,
        Interface::CoSimulation => &CO_SIMULATION_CAPABILITIES,
    }
}
