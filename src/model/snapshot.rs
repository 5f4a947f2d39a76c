//! The bytes of a [`HalfCarModel`] in an FMU state, and the bounds-checked codec they are written
//! with. The payload holds what decides the future: the value stores (every parameter, input
//! and state), the clocks, the initialised flag, the pending input derivatives (the road
//! inputs' too), the damper mode, the road table itself (the file on disk may have changed
//! since), the preview costate the next exact step continues from and the rounding the
//! travelled distance has yet to take back; a generated ISO 8608 road is not stored but regenerated from the parameters, which
//! gives the same bits. The car, the
//! controller and the preview kernel are rebuilt from those exactly as initialisation builds
//! them, which is deterministic, so the restored model continues bit for bit.
//!
//! Not restored exactly: before initialisation, outputs are computed from the last *valid*
//! parameter set, while the bytes only hold the current one; a restored uninitialised model
//! uses the current set if valid, else the defaults. The future after initialisation does not
//! depend on it.

use super::{HalfCarModel, params};
use crate::model::Model;
use crate::model::damper::DamperMode;
use crate::model::preview_costate::Costate;
use crate::model::road::Road;
use crate::model::road_source::{self, ExternalRoad, RoadProfile};
use crate::variables::{N_INTEGERS, N_REALS, N_STRINGS, slot};

/// FNV-1a, 64 bit: detects truncation and corruption of serialized bytes (not tampering).
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// Appends `v`.
pub fn put_u8(out: &mut Vec<u8>, v: u8) {
    out.push(v);
}

/// Appends `v`, little-endian.
pub fn put_u32(out: &mut Vec<u8>, v: u32) {
    out.extend_from_slice(&v.to_le_bytes());
}

/// Appends `v`, little-endian.
pub fn put_u64(out: &mut Vec<u8>, v: u64) {
    out.extend_from_slice(&v.to_le_bytes());
}

/// Appends `v`, little-endian.
pub fn put_i32(out: &mut Vec<u8>, v: i32) {
    out.extend_from_slice(&v.to_le_bytes());
}

/// Appends the bits of `v`, little-endian, so NaN payloads and −0 survive.
pub fn put_f64(out: &mut Vec<u8>, v: f64) {
    put_u64(out, v.to_bits());
}

/// Appends `s` as a u32 byte count and its UTF-8 bytes.
pub fn put_str(out: &mut Vec<u8>, s: &str) {
    // A String parameter longer than 4 GiB cannot come from an FMI host; saturating keeps
    // this total, and the reader then reports the mismatch.
    put_u32(out, u32::try_from(s.len()).unwrap_or(u32::MAX));
    out.extend_from_slice(s.as_bytes());
}

/// Reads what the `put_*` functions wrote; every read is bounds-checked and names what it
/// was reading when the bytes run out.
#[derive(Debug)]
pub struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    /// A reader at the start of `bytes`.
    pub fn new(bytes: &'a [u8]) -> Self {
        Self { bytes, pos: 0 }
    }

    /// Bytes read so far.
    pub fn position(&self) -> usize {
        self.pos
    }

    /// The next `n` bytes.
    pub fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], String> {
        let left = self.bytes.len() - self.pos;
        let chunk = self
            .pos
            .checked_add(n)
            .and_then(|end| self.bytes.get(self.pos..end))
            .ok_or_else(|| {
                format!(
                    "truncated: {what} needs {n} bytes at offset {}, {left} left",
                    self.pos
                )
            })?;
        self.pos += n;
        Ok(chunk)
    }

    fn array<const N: usize>(&mut self, what: &str) -> Result<[u8; N], String> {
        let mut a = [0; N];
        a.copy_from_slice(self.take(N, what)?);
        Ok(a)
    }

    /// One byte.
    pub fn u8(&mut self, what: &str) -> Result<u8, String> {
        Ok(self.array::<1>(what)?[0])
    }

    /// A little-endian u32.
    pub fn u32(&mut self, what: &str) -> Result<u32, String> {
        self.array(what).map(u32::from_le_bytes)
    }

    /// A little-endian u64.
    pub fn u64(&mut self, what: &str) -> Result<u64, String> {
        self.array(what).map(u64::from_le_bytes)
    }

    /// A little-endian i32.
    pub fn i32(&mut self, what: &str) -> Result<i32, String> {
        self.array(what).map(i32::from_le_bytes)
    }

    /// An f64 from its little-endian bits.
    pub fn f64(&mut self, what: &str) -> Result<f64, String> {
        self.u64(what).map(f64::from_bits)
    }

    /// A flag written as 0 or 1.
    pub fn bool(&mut self, what: &str) -> Result<bool, String> {
        match self.u8(what)? {
            0 => Ok(false),
            1 => Ok(true),
            v => Err(format!("{what} is {v}, expected 0 or 1")),
        }
    }

    /// A string written by [`put_str`].
    pub fn str(&mut self, what: &str) -> Result<&'a str, String> {
        let n = self.u32(what)?;
        let n = usize::try_from(n).map_err(|_| format!("{what}: length {n} is too large"))?;
        std::str::from_utf8(self.take(n, what)?).map_err(|_| format!("{what} is not UTF-8"))
    }

    /// A count that must equal `expected`, as written for a value store.
    pub fn count(&mut self, what: &str, expected: usize) -> Result<(), String> {
        let n = self.u32(what)?;
        if usize::try_from(n).ok() == Some(expected) {
            Ok(())
        } else {
            Err(format!("{n} {what}, this FMU has {expected}"))
        }
    }

    /// Everything not read yet (and the reader at the end).
    pub fn rest(&mut self) -> &'a [u8] {
        let rest = self.bytes.get(self.pos..).unwrap_or(&[]);
        self.pos = self.bytes.len();
        rest
    }

    /// Ok when every byte has been read.
    pub fn finish(&self, what: &str) -> Result<(), String> {
        match self.bytes.len() - self.pos {
            0 => Ok(()),
            n => Err(format!("{n} unexpected bytes after {what}")),
        }
    }
}

fn store_len(n: usize) -> u32 {
    // The stores are sized by the generated variable table: a few dozen entries.
    u32::try_from(n).unwrap_or(u32::MAX)
}

/// Writes `m` as an FMU state's model payload.
pub(super) fn save(m: &HalfCarModel, out: &mut Vec<u8>) {
    put_u32(out, store_len(N_REALS));
    for &x in &m.reals {
        put_f64(out, x);
    }
    put_u32(out, store_len(N_INTEGERS));
    for &i in &m.integers {
        put_i32(out, i);
    }
    put_u32(out, store_len(m.strings.len()));
    for s in &m.strings {
        put_str(out, s);
    }
    put_f64(out, m.time);
    put_f64(out, m.start_time);
    put_u8(out, u8::from(m.initialized));
    for &d in &m.input_derivatives {
        put_f64(out, d);
    }
    for &x in &m.inputs {
        put_f64(out, x);
    }
    for &x in m.external.height.iter().chain(&m.external.rate) {
        put_f64(out, x);
    }
    put_i32(out, m.plant.mode as i32);
    if m.initialized && m.plant.profile != RoadProfile::Table {
        // A generated road is a pure function of the stores (regenerated on restore, to the
        // bit); the inputs profile has none.
        put_str(out, "");
    } else if m.initialized {
        // The road actually in use, not its file name: the file may change or vanish. The CSV
        // form is the one Road::parse reads back bit-identical.
        put_str(out, &m.plant.road.to_csv(""));
    }
    // The preview costate the next step continues from (it carries the feed-forward across
    // the road's breakpoints, with the rounding of the steps that made it).
    match m.plant.costate {
        Some(c) => {
            put_u8(out, 1);
            for x in [c.front, c.speed].iter().chain(&c.g) {
                put_f64(out, *x);
            }
        }
        None => put_u8(out, 0),
    }
    // The rounding the travelled distance has yet to take back (below 1 ulp of it).
    put_f64(out, m.distance_carry);
}

/// Replaces `m` by the model that `bytes` (from [`save`]) describe; `m` keeps its resource
/// folder and is unchanged on error.
pub(super) fn restore(m: &mut HalfCarModel, bytes: &[u8]) -> Result<(), String> {
    let mut r = Reader::new(bytes);
    r.count("Real values", N_REALS)?;
    let mut reals = [0.0; N_REALS];
    for x in &mut reals {
        *x = r.f64("a Real value")?;
    }
    r.count("Integer values", N_INTEGERS)?;
    let mut integers = [0; N_INTEGERS];
    for i in &mut integers {
        *i = r.i32("an Integer value")?;
    }
    r.count("String values", N_STRINGS)?;
    let mut strings = Vec::with_capacity(N_STRINGS);
    for _ in 0..N_STRINGS {
        strings.push(r.str("a String value")?.to_owned());
    }
    let time = r.f64("time")?;
    let start_time = r.f64("start time")?;
    let initialized = r.bool("the initialised flag")?;
    let input_derivatives = [r.f64("d(vehicle_speed)/dt")?, r.f64("d(pitch_moment)/dt")?];
    let inputs = [
        r.f64("the speed the model continues from")?,
        r.f64("the pitch moment the model continues from")?,
    ];
    let mut external = [0.0; 4];
    for (x, what) in external.iter_mut().zip([
        "road_height_input_front",
        "road_height_input_rear",
        "d(road_height_input_front)/dt",
        "d(road_height_input_rear)/dt",
    ]) {
        *x = r.f64(what)?;
        params::check_finite(what, *x)?;
    }
    params::check_speed(inputs[0])?;
    params::check_finite("pitch_moment", inputs[1])?;
    let mode_value = r.i32("damper mode")?;
    let mode = DamperMode::from_value(mode_value)?;
    if integers.get(slot::DAMPER_MODE) != Some(&mode_value) {
        return Err(format!(
            "damper mode {mode_value} differs from the damper_mode value {:?}",
            integers.get(slot::DAMPER_MODE)
        ));
    }
    let profile = RoadProfile::from_value(integers.get(slot::ROAD_PROFILE).copied().unwrap_or(0))?;
    let road = if initialized {
        let text = r.str("the road table")?;
        if profile != RoadProfile::Table && !text.is_empty() {
            return Err("a road table is saved with a generated or input road".into());
        }
        let road = match profile {
            RoadProfile::Table => Road::parse(text, "road table")?,
            RoadProfile::Iso8608 => road_source::generate(&integers, &reals)?.0,
            RoadProfile::Inputs => Road::flat(),
        };
        // Only the form `save` writes: a state then serializes back to the very same bytes.
        if profile == RoadProfile::Table && road.to_csv("") != text {
            return Err("the road table is not in the form this FMU writes".into());
        }
        Some(road)
    } else {
        None
    };
    let costate = if r.bool("the preview costate flag")? {
        let front = r.f64("the preview costate's position")?;
        let speed = r.f64("the preview costate's speed")?;
        let mut g = [0.0; 8];
        for x in &mut g {
            *x = r.f64("the preview costate")?;
        }
        if !(front.is_finite() && speed.is_finite() && g.iter().all(|x| x.is_finite())) {
            return Err("the preview costate is not finite".into());
        }
        Some(Costate { front, speed, g })
    } else {
        None
    };
    let distance_carry = r.f64("the travelled distance's carry")?;
    let distance = reals.get(slot::DISTANCE_TRAVELLED).copied().unwrap_or(0.0);
    // A carry is a rounding of the distance: anything larger is not from this FMU.
    let rounding = distance_carry.abs() <= f64::EPSILON * distance.abs();
    if !rounding {
        return Err(format!(
            "the travelled distance's carry {distance_carry} m is not a rounding of {distance} m"
        ));
    }
    r.finish("the model")?;

    let mut restored = HalfCarModel::new(m.resources.clone());
    restored.reals = reals;
    restored.integers = integers;
    restored.strings = strings;
    restored.external = ExternalRoad {
        height: [external[0], external[1]],
        rate: [external[2], external[3]],
    };
    match road {
        // The same construction as fmi2ExitInitializationMode, hence the same car, controller
        // and preview kernel as the saved model had (all are pure functions of the stores).
        Some(road) => restored.exit_initialization_with_road(road)?,
        None => {
            if let Ok((vehicle, control)) = params::from_reals(&restored.reals) {
                restored.plant.set_params(vehicle, control);
            }
            restored.plant.mode = mode;
        }
    }
    restored.time = time;
    restored.start_time = start_time;
    restored.distance_carry = distance_carry;
    restored.input_derivatives = input_derivatives;
    restored.inputs = inputs;
    if initialized {
        restored.plant.ensure_preview(inputs[0]);
        restored.plant.costate = costate;
    }
    // The re-synthesis message would report a design change that did not happen.
    restored.messages.clear();
    restored.outputs_valid = false;
    *m = restored;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv1a64_matches_the_published_test_vectors() {
        // From the FNV reference (draft-eastlake-fnv): "" and "a".
        assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a64(b"foobar"), 0x8594_4171_f739_67e8);
    }

    #[test]
    fn the_reader_reports_truncation_and_trailing_bytes() {
        let mut out = Vec::new();
        put_u32(&mut out, 7);
        put_str(&mut out, "héllo");
        put_f64(&mut out, -0.0);
        let mut r = Reader::new(&out);
        assert_eq!(r.u32("n"), Ok(7));
        assert_eq!(r.str("s"), Ok("héllo"));
        assert_eq!(r.f64("x").map(f64::to_bits), Ok((-0.0f64).to_bits()));
        assert_eq!(r.finish("all"), Ok(()));
        let mut r = Reader::new(&out[..6]);
        r.u32("n").unwrap();
        assert_eq!(
            r.str("s"),
            Err("truncated: s needs 4 bytes at offset 4, 2 left".into())
        );
        let mut r = Reader::new(&out);
        r.u32("n").unwrap();
        assert_eq!(r.finish("n"), Err("18 unexpected bytes after n".into()));
        let huge = [0xff; 4];
        assert!(
            Reader::new(&huge)
                .str("s")
                .unwrap_err()
                .starts_with("truncated")
        );
    }

    fn initialised() -> HalfCarModel {
        let mut m = HalfCarModel::new(None);
        m.set_real(slot::SPRUNG_MASS, 1650.0).unwrap();
        m.set_start_time(0.5);
        m.exit_initialization_with_road(Road::paper_bump()).unwrap();
        m
    }

    #[test]
    fn a_restored_model_continues_bit_for_bit() {
        let mut m = initialised();
        for _ in 0..200 {
            m.do_step(1e-3).unwrap();
        }
        m.set_input_derivative(slot::VEHICLE_SPEED, 1, 3.0).unwrap();
        let mut bytes = Vec::new();
        m.save(&mut bytes);
        let mut copy = HalfCarModel::new(None);
        copy.restore(&bytes).unwrap();
        for _ in 0..300 {
            m.do_step(1e-3).unwrap();
            copy.do_step(1e-3).unwrap();
            for s in 0..N_REALS {
                assert_eq!(
                    m.get_real(s).to_bits(),
                    copy.get_real(s).to_bits(),
                    "slot {s}"
                );
            }
        }
        // The copy saves to the same bytes: nothing is lost or invented on the way.
        let (mut a, mut b) = (Vec::new(), Vec::new());
        m.save(&mut a);
        copy.save(&mut b);
        assert_eq!(a, b);
    }

    #[test]
    fn an_uninitialised_model_round_trips_its_settings() {
        let mut m = HalfCarModel::new(None);
        m.set_real(slot::DAMPING_FRONT, 900.0).unwrap();
        m.set_integer(slot::DAMPER_MODE, 2).unwrap();
        m.set_string(slot::ROAD_TABLE, "other.csv").unwrap();
        m.set_start_time(1.0);
        let mut bytes = Vec::new();
        m.save(&mut bytes);
        let mut copy = HalfCarModel::new(None);
        copy.restore(&bytes).unwrap();
        assert_eq!(copy.get_string(slot::ROAD_TABLE), "other.csv");
        // Initialised alike afterwards, they run alike.
        for x in [&mut m, &mut copy] {
            x.exit_initialization_with_road(Road::paper_bump()).unwrap();
            for _ in 0..100 {
                x.do_step(1e-3).unwrap();
            }
        }
        for s in 0..N_REALS {
            assert_eq!(
                m.get_real(s).to_bits(),
                copy.get_real(s).to_bits(),
                "slot {s}"
            );
        }
        assert_eq!(copy.get_integer(slot::DAMPER_MODE), 2);
    }

    #[test]
    fn bad_payloads_are_refused_and_leave_the_model_alone() {
        let m = initialised();
        let mut bytes = Vec::new();
        m.save(&mut bytes);
        let mut target = HalfCarModel::new(None);
        target.set_real(slot::SPRUNG_MASS, 1234.0).unwrap();
        for n in [0, 3, 4, 100, bytes.len() - 1] {
            let e = target.restore(&bytes[..n]).unwrap_err();
            assert!(e.starts_with("truncated: "), "{n}: {e}");
        }
        let mut longer = bytes.clone();
        longer.push(0);
        assert_eq!(
            target.restore(&longer),
            Err("1 unexpected bytes after the model".into())
        );
        let mut wrong = bytes.clone();
        wrong[0] ^= 1;
        assert!(target.restore(&wrong).unwrap_err().contains("Real values"));
        assert_eq!(target.get_real(slot::SPRUNG_MASS), 1234.0);
    }
}
