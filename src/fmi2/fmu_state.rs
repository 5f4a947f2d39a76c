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
//! The instance owns every state it hands out, in a registry ([`Instance::fmu_states`]); the
//! host's `fmi2FMUstate` is only ever compared with the registry's addresses, never read
//! through, so a freed, foreign or forged pointer is a logged fmi2Error, not a read of memory
//! that is not ours.

use super::instance::{Instance, Outcome};
use super::state_machine::{self, Function, Interface, State};
use super::status::{OK, Status};
use crate::model::Model;
use crate::model::car_model::snapshot::{self, Reader, put_f64, put_str, put_u8, put_u32, put_u64};
use crate::variables::{
    CO_SIMULATION_CAPABILITIES, Capabilities, GUID, MODEL_EXCHANGE_CAPABILITIES,
};
use fmi_sys::fmi2::fmi2FMUstate;

/// First bytes of every serialized FMU state of this FMU.
pub const SERIAL_MAGIC: [u8; 8] = *b"HCARFMU2";
/// Version of the serialized layout; bumped whenever it changes.
pub const FORMAT_VERSION: u32 = 3;

/// State-machine states by their serialized code (the index).
const STATES: [State; 8] = [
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
    interface: Interface,
    state: State,
    model: M,
    start_time: f64,
    stop_time: Option<f64>,
    time: f64,
}

impl<M: Model> FmuState<M> {
    /// The serialized form (see the module doc).
    fn to_bytes(&self) -> Vec<u8> {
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
fn payload_of(bytes: &[u8]) -> Result<&[u8], String> {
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

impl<M: Model> Instance<M> {
    fn fmu_states_enabled(&self, f: Function) -> Result<(), Status> {
        self.check(f)?;
        if self.fmu_state_enabled {
            Ok(())
        } else {
            self.unsupported(f, "canGetAndSetFMUstate").map(|_| ())
        }
    }

    fn serialization_enabled(&self, f: Function) -> Result<(), Status> {
        self.check(f)?;
        if capabilities(self.interface).can_serialize_fmu_state {
            Ok(())
        } else {
            self.unsupported(f, "canSerializeFMUstate").map(|_| ())
        }
    }

    fn snapshot(&self) -> FmuState<M> {
        FmuState {
            interface: self.interface,
            state: self.state,
            model: self.model.clone(),
            start_time: self.start_time,
            stop_time: self.stop_time,
            time: self.time,
        }
    }

    /// The position in the registry of the state the host calls `p`, if this instance handed
    /// it out and it is not freed; `p` is compared, never dereferenced.
    fn registered(&self, f: Function, p: fmi2FMUstate) -> Result<usize, Status> {
        if p.is_null() {
            return Err(self.fail(&format!("{f}: FMUstate is NULL")));
        }
        self.fmu_states
            .iter()
            .position(|s| std::ptr::eq(&raw const **s, p.cast_const().cast()))
            .ok_or_else(|| {
                self.fail(&format!(
                    "{f}: FMUstate {p:p} is not an FMU state of this instance (never handed out \
                     by its fmi2GetFMUstate or fmi2DeSerializeFMUstate, or already freed)"
                ))
            })
    }

    /// Stores `snapshot` in `*slot`: a new registered state for NULL, else the registered one
    /// there overwritten (the host keeps its pointer).
    fn store(
        &mut self,
        f: Function,
        slot: &mut fmi2FMUstate,
        snapshot: FmuState<M>,
    ) -> Result<(), Status> {
        if slot.is_null() {
            let mut saved = Box::new(snapshot);
            // The host's handle: the address of the boxed state, which a Vec move keeps.
            *slot = (&raw mut *saved).cast();
            self.fmu_states.push(saved);
        } else {
            let i = self.registered(f, *slot)?;
            *self.fmu_states[i] = snapshot;
        }
        Ok(())
    }

    /// fmi2GetFMUstate: a new snapshot in `*slot`, or the registered one already there
    /// overwritten.
    pub fn get_fmu_state(&mut self, slot: Option<&mut fmi2FMUstate>) -> Outcome {
        let f = Function::GetFMUstate;
        self.fmu_states_enabled(f)?;
        let slot = self.non_null(f, "FMUstate", slot)?;
        let snapshot = self.snapshot();
        self.store(f, slot, snapshot)?;
        Ok(OK)
    }

    /// fmi2SetFMUstate: continue from the snapshot, state-machine state included (so a host
    /// may restart from a saved state after an error).
    pub fn set_fmu_state(&mut self, state: fmi2FMUstate) -> Outcome {
        let f = Function::SetFMUstate;
        self.fmu_states_enabled(f)?;
        let i = self.registered(f, state)?;
        let saved = &self.fmu_states[i];
        self.model.clone_from(&saved.model);
        self.state = saved.state;
        self.start_time = saved.start_time;
        self.stop_time = saved.stop_time;
        self.time = saved.time;
        Ok(OK)
    }

    /// fmi2FreeFMUstate: frees `*slot` and sets it to NULL; NULL (either level) is a no-op.
    pub fn free_fmu_state(&mut self, slot: Option<&mut fmi2FMUstate>) -> Outcome {
        let f = Function::FreeFMUstate;
        self.check(f)?;
        let Some(slot) = slot.filter(|s| !s.is_null()) else {
            return Ok(OK);
        };
        let i = self.registered(f, *slot)?;
        drop(self.fmu_states.swap_remove(i));
        *slot = std::ptr::null_mut();
        Ok(OK)
    }

    /// The serialized bytes of the registered state `state`.
    fn serialized(&self, f: Function, state: fmi2FMUstate) -> Result<Vec<u8>, Status> {
        self.serialization_enabled(f)?;
        let i = self.registered(f, state)?;
        Ok(self.fmu_states[i].to_bytes())
    }

    /// fmi2SerializedFMUstateSize.
    pub fn serialized_fmu_state_size(
        &self,
        state: fmi2FMUstate,
        size: Option<&mut usize>,
    ) -> Outcome {
        let f = Function::SerializedFMUstateSize;
        let bytes = self.serialized(f, state)?;
        *self.non_null(f, "size", size)? = bytes.len();
        Ok(OK)
    }

    /// fmi2SerializeFMUstate: `buffer` must be exactly fmi2SerializedFMUstateSize long.
    pub fn serialize_fmu_state(&self, state: fmi2FMUstate, buffer: Option<&mut [u8]>) -> Outcome {
        let f = Function::SerializeFMUstate;
        let bytes = self.serialized(f, state)?;
        let buffer = self.non_null(f, "serializedState", buffer)?;
        if buffer.len() != bytes.len() {
            return Err(self.fail(&format!(
                "{f}: size is {}, the state needs exactly {} bytes (fmi2SerializedFMUstateSize)",
                buffer.len(),
                bytes.len()
            )));
        }
        buffer.copy_from_slice(&bytes);
        Ok(OK)
    }

    /// Rebuilds a snapshot from serialized bytes (header checked, then the payload).
    fn deserialized(&self, bytes: &[u8]) -> Result<FmuState<M>, String> {
        let mut r = Reader::new(payload_of(bytes)?);
        let interface = match r.u8("the interface")? {
            0 => Interface::ModelExchange,
            1 => Interface::CoSimulation,
            v => return Err(format!("interface code {v} is not 0 or 1")),
        };
        if interface != self.interface {
            return Err(format!(
                "the state was saved by a {interface} instance, this one is {}",
                self.interface
            ));
        }
        let code = r.u8("the instance state")?;
        let state = STATES
            .get(usize::from(code))
            .copied()
            .filter(|&s| state_machine::allowed(Function::GetFMUstate, interface).contains(s))
            .ok_or_else(|| format!("instance state code {code} is not one a state is saved in"))?;
        let start_time = r.f64("the start time")?;
        let stop_defined = r.bool("the stop-time flag")?;
        let stop_time = r.f64("the stop time")?;
        // An undefined stop time is written as +0, so a state serializes back identically.
        if !stop_defined && stop_time.to_bits() != 0 {
            return Err(format!("stop time {stop_time} given but flagged undefined"));
        }
        let time = r.f64("the time")?;
        let rest = r.rest();
        let mut model = M::new(self.resources.clone());
        model.restore(rest)?;
        Ok(FmuState {
            interface,
            state,
            model,
            start_time,
            stop_time: stop_defined.then_some(stop_time),
            time,
        })
    }

    /// fmi2DeSerializeFMUstate: a new state in `*slot` (or the one there overwritten) from
    /// bytes of fmi2SerializeFMUstate, possibly of another instance or process. Anything not
    /// exactly such bytes of this FMU is refused with the reason logged; the instance itself
    /// is never touched.
    pub fn deserialize_fmu_state(
        &mut self,
        bytes: Option<&[u8]>,
        slot: Option<&mut fmi2FMUstate>,
    ) -> Outcome {
        let f = Function::DeSerializeFMUstate;
        self.serialization_enabled(f)?;
        let bytes = self.non_null(f, "serializedState", bytes)?;
        let slot = self.non_null(f, "FMUstate", slot)?;
        let snapshot = self
            .deserialized(bytes)
            .map_err(|m| self.fail(&format!("{f}: {m}")))?;
        self.store(f, slot, snapshot)?;
        Ok(OK)
    }
}

#[cfg(test)]
mod tests {
    use super::super::instance::tests::{Inst, get1, initialised_cs, last};
    use super::super::logger::tests::Sink;
    use super::super::status::ERROR;
    use super::*;
    use std::ptr::null_mut;

    /// Whether the final modelDescription.xml sets `flag="true"` on `interface`'s element:
    /// an independent reading of the XML, to check the generated constants against.
    fn declared(interface: Interface, flag: &str) -> bool {
        let xml = crate::variables::MODEL_DESCRIPTION;
        let tag = match interface {
            Interface::ModelExchange => "<ModelExchange",
            Interface::CoSimulation => "<CoSimulation",
        };
        let start = xml.find(tag).unwrap();
        let element = &xml[start..start + xml[start..].find('>').unwrap()];
        element
            .split_whitespace()
            .any(|a| a.trim_end_matches('/') == format!("{flag}=\"true\""))
    }

    #[test]
    fn generated_capabilities_are_the_model_descriptions() {
        for interface in [Interface::ModelExchange, Interface::CoSimulation] {
            let c = capabilities(interface);
            assert_eq!(
                c.can_get_and_set_fmu_state,
                declared(interface, "canGetAndSetFMUstate")
            );
            assert_eq!(
                c.can_serialize_fmu_state,
                declared(interface, "canSerializeFMUstate")
            );
            assert_eq!(
                c.provides_directional_derivative,
                declared(interface, "providesDirectionalDerivative")
            );
            assert!(c.can_get_and_set_fmu_state && c.provides_directional_derivative);
        }
    }

    /// Serializes the state in `slot` through the instance's functions.
    fn bytes_of(i: &Inst, slot: fmi2FMUstate) -> Vec<u8> {
        let mut n = 0;
        i.serialized_fmu_state_size(slot, Some(&mut n)).unwrap();
        let mut bytes = vec![0; n];
        i.serialize_fmu_state(slot, Some(&mut bytes)).unwrap();
        bytes
    }

    #[test]
    fn serialized_states_round_trip_and_carry_the_header() {
        let sink = Sink::default();
        let mut i = initialised_cs(&sink);
        i.do_step(0.0, 0.1).unwrap();
        let mut slot: fmi2FMUstate = null_mut();
        {
            i.get_fmu_state(Some(&mut slot)).unwrap();
            let bytes = bytes_of(&i, slot);
            assert_eq!(bytes[..8], SERIAL_MAGIC);
            assert_eq!(bytes[8..12], FORMAT_VERSION.to_le_bytes());
            let guid_len = GUID.len() as u32;
            assert_eq!(bytes[12..16], guid_len.to_le_bytes());
            assert_eq!(&bytes[16..16 + GUID.len()], GUID.as_bytes());
            let n = bytes.len();
            assert_eq!(
                bytes[n - 8..],
                snapshot::fnv1a64(&bytes[..n - 8]).to_le_bytes()
            );
            // A buffer of the wrong size is refused.
            let mut short = vec![0; n - 1];
            assert_eq!(i.serialize_fmu_state(slot, Some(&mut short)), Err(ERROR));
            assert!(last(&sink).message.contains("needs exactly"));
            // Into a new state, then continue from it: the clocks and the model come back.
            let mut copy: fmi2FMUstate = null_mut();
            i.deserialize_fmu_state(Some(&bytes), Some(&mut copy))
                .unwrap();
            i.do_step(0.1, 0.1).unwrap();
            let ahead = i.model().x;
            i.set_fmu_state(copy).unwrap();
            assert_eq!(
                (i.time, i.stop_time, i.state()),
                (0.1, Some(1.0), State::StepComplete)
            );
            i.do_step(0.1, 0.1).unwrap();
            assert_eq!(i.model().x, ahead);
            // Deserializing into an existing state reuses it.
            let before = copy;
            i.deserialize_fmu_state(Some(&bytes), Some(&mut copy))
                .unwrap();
            assert_eq!(copy, before);
            assert_eq!(bytes_of(&i, copy), bytes);
            i.free_fmu_state(Some(&mut copy)).unwrap();
            i.free_fmu_state(Some(&mut slot)).unwrap();
        }
    }

    #[test]
    fn bad_bytes_are_refused_with_the_reason() {
        let sink = Sink::default();
        let mut i = initialised_cs(&sink);
        let mut slot: fmi2FMUstate = null_mut();
        {
            i.get_fmu_state(Some(&mut slot)).unwrap();
            let good = bytes_of(&i, slot);
            let mut refused = |bytes: &[u8]| {
                let mut s: fmi2FMUstate = null_mut();
                assert_eq!(
                    i.deserialize_fmu_state(Some(bytes), Some(&mut s)),
                    Err(ERROR)
                );
                assert!(s.is_null());
                last(&sink).message
            };
            let flipped = |at: usize| {
                let mut b = good.clone();
                b[at] ^= 0x10;
                b
            };
            let n = good.len();
            assert!(refused(&flipped(0)).contains("wrong magic number"));
            assert!(refused(&flipped(8)).contains("format version"));
            assert!(refused(&flipped(17)).contains("GUID mismatch"));
            assert!(refused(&flipped(16 + GUID.len())).contains("length mismatch"));
            assert!(refused(&flipped(n - 20)).contains("checksum mismatch"));
            assert!(refused(&flipped(n - 1)).contains("checksum mismatch"));
            assert!(refused(&good[..n - 1]).contains("length mismatch"));
            assert!(refused(&good[..5]).contains("truncated: the magic number"));
            assert!(refused(&[]).starts_with("fmi2DeSerializeFMUstate: truncated"));
            // A ME state does not go into a CS instance, even with a valid checksum.
            let mut me = good.clone();
            let at = 16 + GUID.len() + 8;
            me[at] = 0;
            let sum = snapshot::fnv1a64(&me[..n - 8]);
            me[n - 8..].copy_from_slice(&sum.to_le_bytes());
            assert_eq!(
                refused(&me),
                "fmi2DeSerializeFMUstate: the state was saved by a Model Exchange instance, \
                 this one is Co-Simulation"
            );
            assert_eq!(i.deserialize_fmu_state(None, Some(&mut slot)), Err(ERROR));
            // Still usable.
            i.do_step(0.0, 0.1).unwrap();
            i.free_fmu_state(Some(&mut slot)).unwrap();
        }
    }

    #[test]
    fn get_set_free_round_trip_when_enabled() {
        let sink = Sink::default();
        let mut i = initialised_cs(&sink);
        i.fmu_state_enabled = true;
        i.set_real_input_derivatives(Some(&[26]), Some(&[1]), Some(&[1.0]))
            .unwrap();
        i.do_step(0.0, 0.1).unwrap();
        let mut slot: fmi2FMUstate = null_mut();
        {
            i.get_fmu_state(Some(&mut slot)).unwrap();
            assert!(!slot.is_null());
            let saved = i.model().x;
            i.set_real(Some(&[1]), Some(&[1500.0])).unwrap();
            i.do_step(0.1, 0.1).unwrap();
            let first_run = i.model().x;
            assert_ne!(first_run, saved);
            i.terminate().unwrap();
            // Back to t = 0.1 in StepComplete with the old parameters, and the same step again.
            i.set_fmu_state(slot).unwrap();
            assert_eq!(i.state(), State::StepComplete);
            assert_eq!(i.time, 0.1);
            assert_eq!(i.model().x, saved);
            assert_eq!(get1(&mut i, "sprung_mass"), 1700.0);
            i.do_step(0.1, 0.1).unwrap();
            assert_eq!(i.model().x, first_run);
            // Reuse keeps the host's pointer.
            let before = slot;
            i.get_fmu_state(Some(&mut slot)).unwrap();
            assert_eq!(slot, before);
            i.free_fmu_state(Some(&mut slot)).unwrap();
            assert!(slot.is_null());
        }
    }

    #[test]
    fn only_registered_states_are_used_and_nothing_is_read_through_the_host_pointer() {
        // Issue 11, finding 5. Before, each of these was dereferenced to check a magic number:
        // the unmapped addresses below crashed the test process (SIGSEGV), a double free read
        // freed memory.
        let sink = Sink::default();
        let mut i = initialised_cs(&sink);
        i.fmu_state_enabled = true;
        let refused = |i: &mut Inst, what: &str, call: &mut dyn FnMut(&mut Inst) -> Outcome| {
            assert_eq!(call(i), Err(ERROR), "{what}");
            let m = last(&sink).message;
            assert!(
                m.contains("is not an FMU state of this instance"),
                "{what}: {m}"
            );
        };
        // A state of the right type that this instance did not hand out.
        let mut fake = Box::new(i.snapshot());
        let foreign: fmi2FMUstate = (&raw mut *fake).cast();
        // Addresses no allocation owns: page 0 and an odd, misaligned one.
        let unmapped = [8usize as fmi2FMUstate, 0x7 as fmi2FMUstate, foreign];
        for p in unmapped {
            refused(&mut i, "set", &mut |i| i.set_fmu_state(p));
            refused(&mut i, "size", &mut |i| {
                i.serialized_fmu_state_size(p, Some(&mut 0))
            });
            refused(&mut i, "serialize", &mut |i| {
                i.serialize_fmu_state(p, Some(&mut [0; 4]))
            });
            let mut q = p;
            refused(&mut i, "free", &mut |i| i.free_fmu_state(Some(&mut q)));
            assert_eq!(q, p, "a refused free leaves the host's pointer");
            let mut q = p;
            refused(&mut i, "get into", &mut |i| i.get_fmu_state(Some(&mut q)));
        }
        // A double free: the second is refused, the first state is gone from the registry.
        let mut slot: fmi2FMUstate = null_mut();
        i.get_fmu_state(Some(&mut slot)).unwrap();
        let copy = slot;
        i.free_fmu_state(Some(&mut slot)).unwrap();
        assert!(slot.is_null());
        let mut again = copy;
        refused(&mut i, "double free", &mut |i| {
            i.free_fmu_state(Some(&mut again))
        });
        refused(&mut i, "use after free", &mut |i| i.set_fmu_state(copy));
        assert!(i.fmu_states.is_empty());
        // A state of another instance of the same FMU is that instance's, not this one's.
        let sink2 = Sink::default();
        let mut other = initialised_cs(&sink2);
        other.fmu_state_enabled = true;
        let mut theirs: fmi2FMUstate = null_mut();
        other.get_fmu_state(Some(&mut theirs)).unwrap();
        refused(&mut i, "another instance's", &mut |i| {
            i.set_fmu_state(theirs)
        });
        other.free_fmu_state(Some(&mut theirs)).unwrap();
        assert_eq!(i.set_fmu_state(null_mut()), Err(ERROR));
        drop(fake);
    }
}
