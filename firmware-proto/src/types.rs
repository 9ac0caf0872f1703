//! Field types shared by the messages: scaled pressure, CAN node id, flag sets, Ack codes.

use core::fmt;

/// A gauge pressure as carried on the wire: a signed 16-bit count of 10 Pa steps.
///
/// Range -327 680 Pa (raw -32768) to +327 660 Pa (raw 32766). The raw value 32767 (`0x7FFF`)
/// is [`Pressure::NONE`]: "no valid reading" in a sample, "leave this channel unchanged" in
/// [`SetPressures`](crate::SetPressures).
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Pressure(i16);

impl Pressure {
    /// Pa per raw step.
    pub const PA_PER_STEP: i32 = 10;
    /// The reserved raw value `0x7FFF`: no valid reading / leave unchanged.
    pub const NONE: Pressure = Pressure(0x7FFF);
    /// The lowest representable pressure, -327 680 Pa.
    pub const MIN: Pressure = Pressure(i16::MIN);
    /// The highest representable pressure, +327 660 Pa.
    pub const MAX: Pressure = Pressure(0x7FFE);
    /// Zero gauge (atmospheric).
    pub const ZERO: Pressure = Pressure(0);

    /// The pressure with this raw wire value (any `i16`; `0x7FFF` is [`Pressure::NONE`]).
    pub const fn from_raw(raw: i16) -> Pressure {
        Pressure(raw)
    }

    /// The raw wire value.
    pub const fn raw(self) -> i16 {
        self.0
    }

    /// The nearest representable pressure to `pa` Pa (halves round away from zero), saturated
    /// to [`Pressure::MIN`]..=[`Pressure::MAX`]; never [`Pressure::NONE`].
    pub const fn from_pa(pa: i32) -> Pressure {
        let pa = pa as i64;
        let steps = if pa >= 0 {
            (pa + 5) / 10
        } else {
            (pa - 5) / 10
        };
        let steps = if steps < Self::MIN.0 as i64 {
            Self::MIN.0 as i64
        } else if steps > Self::MAX.0 as i64 {
            Self::MAX.0 as i64
        } else {
            steps
        };
        Pressure(steps as i16)
    }

    /// Like [`Pressure::from_pa`] for a floating-point value; `None` for NaN.
    pub fn from_pa_f64(pa: f64) -> Option<Pressure> {
        if pa.is_nan() {
            return None;
        }
        let steps = pa / 10.0;
        // `as` saturates; adding +-0.5 then truncating rounds halves away from zero.
        let steps = if steps >= 0.0 {
            (steps + 0.5) as i64
        } else {
            (steps - 0.5) as i64
        };
        let steps = steps.clamp(Self::MIN.0 as i64, Self::MAX.0 as i64);
        Some(Pressure(steps as i16))
    }

    /// The pressure in Pa, or `None` for [`Pressure::NONE`].
    pub const fn to_pa(self) -> Option<i32> {
        if self.is_none() {
            None
        } else {
            Some(self.0 as i32 * Self::PA_PER_STEP)
        }
    }

    /// The pressure in Pa as `f64`, or `None` for [`Pressure::NONE`].
    pub fn to_pa_f64(self) -> Option<f64> {
        self.to_pa().map(f64::from)
    }

    /// Whether this is the reserved value [`Pressure::NONE`].
    pub const fn is_none(self) -> bool {
        self.0 == Self::NONE.0
    }

    /// Whether this is an actual pressure (not [`Pressure::NONE`]).
    pub const fn is_some(self) -> bool {
        !self.is_none()
    }
}

impl fmt::Debug for Pressure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.to_pa() {
            Some(pa) => write!(f, "{pa} Pa"),
            None => f.write_str("NONE"),
        }
    }
}

/// A CAN node id, 0..=15: the low four bits of every CAN identifier.
///
/// On host-to-board frames it names the destination board, on board-to-host frames the
/// sending board.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct NodeId(u8);

impl NodeId {
    /// The highest node id.
    pub const MAX: u8 = 15;

    /// The node id `id`, if it is at most [`NodeId::MAX`].
    pub const fn new(id: u8) -> Option<NodeId> {
        if id <= Self::MAX {
            Some(NodeId(id))
        } else {
            None
        }
    }

    /// The node id in the low four bits of `bits` (the upper bits are ignored).
    pub const fn from_low_bits(bits: u8) -> NodeId {
        NodeId(bits & 0x0F)
    }

    /// The number 0..=15.
    pub const fn get(self) -> u8 {
        self.0
    }
}

/// Writes the set flag names of `bits` separated by `|`, or `0` when none.
fn fmt_flags(f: &mut fmt::Formatter<'_>, bits: u32, names: &[(u32, &str)]) -> fmt::Result {
    let mut rest = bits;
    let mut first = true;
    for &(bit, name) in names {
        if rest & bit != 0 {
            if !first {
                f.write_str("|")?;
            }
            f.write_str(name)?;
            rest &= !bit;
            first = false;
        }
    }
    if rest != 0 {
        if !first {
            f.write_str("|")?;
        }
        write!(f, "{rest:#x}")?;
        first = false;
    }
    if first {
        f.write_str("0")?;
    }
    Ok(())
}

/// The flag byte of a [`Sample`](crate::Sample). Bits not named here are reserved: senders
/// set them to 0, receivers ignore them (they are carried through unchanged).
#[derive(Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct SampleFlags(pub u8);

impl SampleFlags {
    /// Bit 0: the tip-contact switch at the front of the robot is closed.
    pub const TIP_CONTACT: SampleFlags = SampleFlags(1 << 0);
    /// Bit 1: at least one fault flag of [`StatusFlags::FAULTS`] is set; read the board's
    /// [`Status`](crate::Status).
    pub const FAULT: SampleFlags = SampleFlags(1 << 1);

    /// Whether every bit of `other` is set here.
    pub const fn contains(self, other: SampleFlags) -> bool {
        self.0 & other.0 == other.0
    }

    /// These flags with the bits of `other` set as well.
    pub const fn with(self, other: SampleFlags) -> SampleFlags {
        SampleFlags(self.0 | other.0)
    }

    /// Whether the tip-contact switch is closed.
    pub const fn tip_contact(self) -> bool {
        self.contains(Self::TIP_CONTACT)
    }
}

impl fmt::Debug for SampleFlags {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt_flags(f, u32::from(self.0), &[(1, "TIP_CONTACT"), (2, "FAULT")])
    }
}

/// The flag word of a [`Status`](crate::Status). Bits not named here are reserved: senders set
/// them to 0, receivers ignore them (they are carried through unchanged).
#[derive(Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct StatusFlags(pub u16);

impl StatusFlags {
    /// Bit 0 (latched): the watchdog expired; every channel was vented and the supply closed.
    /// Set-points are refused with [`AckStatus::FAULTED`] until a `Configure` or `ClearFaults`.
    pub const WATCHDOG_TRIPPED: StatusFlags = StatusFlags(1 << 0);
    /// Bit 1 (latched): a channel's pressure exceeded its limit and was vented. Set-points are
    /// refused with [`AckStatus::FAULTED`] until a `ClearFaults` (once the pressure is back).
    pub const OVER_PRESSURE: StatusFlags = StatusFlags(1 << 1);
    /// Bit 2 (live): at least one configured channel's sensor gives no valid reading.
    pub const SENSOR_FAULT: StatusFlags = StatusFlags(1 << 2);
    /// Bit 3 (live): the supply pressure is below what the board needs to regulate.
    pub const SUPPLY_LOW: StatusFlags = StatusFlags(1 << 3);
    /// Bit 4 (state): the master supply valve is closed.
    pub const SUPPLY_CLOSED: StatusFlags = StatusFlags(1 << 4);
    /// Bit 5 (state): no `Configure` has been accepted since the board reset.
    pub const UNCONFIGURED: StatusFlags = StatusFlags(1 << 5);
    /// The fault bits (0..=3): any of them set makes [`SampleFlags::FAULT`] set in samples.
    pub const FAULTS: StatusFlags = StatusFlags(0b1111);

    /// Whether every bit of `other` is set here.
    pub const fn contains(self, other: StatusFlags) -> bool {
        self.0 & other.0 == other.0
    }

    /// Whether any bit of `other` is set here.
    pub const fn intersects(self, other: StatusFlags) -> bool {
        self.0 & other.0 != 0
    }

    /// These flags with the bits of `other` set as well.
    pub const fn with(self, other: StatusFlags) -> StatusFlags {
        StatusFlags(self.0 | other.0)
    }
}

impl fmt::Debug for StatusFlags {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt_flags(
            f,
            u32::from(self.0),
            &[
                (1, "WATCHDOG_TRIPPED"),
                (2, "OVER_PRESSURE"),
                (4, "SENSOR_FAULT"),
                (8, "SUPPLY_LOW"),
                (16, "SUPPLY_CLOSED"),
                (32, "UNCONFIGURED"),
            ],
        )
    }
}

/// The result code of an [`Ack`](crate::Ack).
///
/// A newtype rather than an enum so that codes added by later minor versions still decode:
/// a host treats any code other than [`AckStatus::OK`] as a rejection.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct AckStatus(pub u8);

impl AckStatus {
    /// 0: accepted and applied.
    pub const OK: AckStatus = AckStatus(0);
    /// 1: a set-point or limit outside what the channel allows (above the channel's
    /// `max_pressure` or the board's hardware limit, or below 0 on a board without vacuum).
    pub const OVER_LIMIT: AckStatus = AckStatus(1);
    /// 2: the channel does not exist on this board.
    pub const BAD_CHANNEL: AckStatus = AckStatus(2);
    /// 3: good CRC but unknown type or wrong length for its type.
    pub const BAD_MESSAGE: AckStatus = AckStatus(3);
    /// 4: a field has a value outside its defined range (e.g. unknown mode, sample rate too
    /// high, `NONE` as a single set-point).
    pub const BAD_VALUE: AckStatus = AckStatus(4);
    /// 5: the command does not fit the channel's mode (valves on a regulator channel, or a
    /// set-point on a valve-pair channel of a board without closed-loop valve control).
    pub const WRONG_MODE: AckStatus = AckStatus(5);
    /// 6: the channel has not been configured since reset.
    pub const NOT_CONFIGURED: AckStatus = AckStatus(6);
    /// 7: refused because a latched fault is set (watchdog tripped or over-pressure).
    pub const FAULTED: AckStatus = AckStatus(7);

    /// Whether the message was accepted.
    pub const fn is_ok(self) -> bool {
        self.0 == 0
    }

    /// The lower-case name of a code defined in protocol 1.0, `None` for other codes.
    pub const fn name(self) -> Option<&'static str> {
        Some(match self.0 {
            0 => "ok",
            1 => "over_limit",
            2 => "bad_channel",
            3 => "bad_message",
            4 => "bad_value",
            5 => "wrong_mode",
            6 => "not_configured",
            7 => "faulted",
            _ => return None,
        })
    }
}

impl fmt::Debug for AckStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.name() {
            Some(name) => f.write_str(name),
            None => write!(f, "reserved({})", self.0),
        }
    }
}

/// The optional features of a board, in [`BoardCapabilities`](crate::BoardCapabilities)
/// (1.1). Bits not named here are reserved: sent as 0, ignored by receivers.
#[derive(Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct BoardFeatures(pub u8);

impl BoardFeatures {
    /// Bit 0: the board speaks the checked CAN encoding (README section 5.7). Every 1.1 board
    /// with a CAN interface sets it, also when answering on serial, where it means nothing
    /// (serial frames always carry their CRC-16; a host on serial ignores it).
    pub const CAN_CHECK: BoardFeatures = BoardFeatures(1 << 0);

    /// Whether every bit of `other` is set here.
    pub const fn contains(self, other: BoardFeatures) -> bool {
        self.0 & other.0 == other.0
    }
}

impl fmt::Debug for BoardFeatures {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt_flags(f, u32::from(self.0), &[(1, "CAN_CHECK")])
    }
}

/// The modes one channel's hardware supports, in
/// [`ChannelCapabilities`](crate::ChannelCapabilities) (1.1). Bits not named here are
/// reserved.
#[derive(Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct ChannelModes(pub u8);

impl ChannelModes {
    /// Bit 0: `regulator`.
    pub const REGULATOR: ChannelModes = ChannelModes(1 << 0);
    /// Bit 1: `valve_pair`.
    pub const VALVE_PAIR: ChannelModes = ChannelModes(1 << 1);
    /// Bit 2: in `valve_pair` mode the board closes the loop on the channel's sensor, so the
    /// channel also takes set-points.
    pub const CLOSED_LOOP: ChannelModes = ChannelModes(1 << 2);

    /// Whether every bit of `other` is set here.
    pub const fn contains(self, other: ChannelModes) -> bool {
        self.0 & other.0 == other.0
    }

    /// These modes with the bits of `other` set as well.
    pub const fn with(self, other: ChannelModes) -> ChannelModes {
        ChannelModes(self.0 | other.0)
    }

    /// Whether the channel supports `mode`.
    pub const fn supports(self, mode: ChannelMode) -> bool {
        match mode {
            ChannelMode::Regulator => self.contains(Self::REGULATOR),
            ChannelMode::ValvePair => self.contains(Self::VALVE_PAIR),
        }
    }
}

impl fmt::Debug for ChannelModes {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt_flags(
            f,
            u32::from(self.0),
            &[(1, "REGULATOR"), (2, "VALVE_PAIR"), (4, "CLOSED_LOOP")],
        )
    }
}

/// How a channel's valves are driven, set by [`Configure`](crate::Configure).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ChannelMode {
    /// 0: a proportional pressure regulator; driven by set-points.
    Regulator,
    /// 1: an inlet/exhaust valve pair; driven open loop by `SetValves` duty cycles (and by
    /// set-points if the board closes the loop on the channel's sensor).
    ValvePair,
}

impl ChannelMode {
    /// The wire code.
    pub const fn code(self) -> u8 {
        match self {
            ChannelMode::Regulator => 0,
            ChannelMode::ValvePair => 1,
        }
    }

    /// The mode with this wire code, if defined.
    pub const fn from_code(code: u8) -> Option<ChannelMode> {
        match code {
            0 => Some(ChannelMode::Regulator),
            1 => Some(ChannelMode::ValvePair),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pressure_scaling() {
        assert_eq!(Pressure::from_pa(0).raw(), 0);
        assert_eq!(Pressure::from_pa(14).raw(), 1);
        assert_eq!(Pressure::from_pa(15).raw(), 2);
        assert_eq!(Pressure::from_pa(-15).raw(), -2);
        assert_eq!(Pressure::from_pa(-14).raw(), -1);
        assert_eq!(Pressure::from_pa(100_000).to_pa(), Some(100_000));
        assert_eq!(Pressure::from_pa(i32::MAX), Pressure::MAX);
        assert_eq!(Pressure::from_pa(i32::MIN), Pressure::MIN);
        assert_eq!(Pressure::MAX.to_pa(), Some(327_660));
        assert_eq!(Pressure::MIN.to_pa(), Some(-327_680));
        assert_eq!(Pressure::NONE.to_pa(), None);
        assert_eq!(Pressure::from_pa_f64(f64::NAN), None);
        assert_eq!(Pressure::from_pa_f64(1e12), Some(Pressure::MAX));
        assert_eq!(Pressure::from_pa_f64(-1e12), Some(Pressure::MIN));
        assert_eq!(Pressure::from_pa_f64(25.0), Some(Pressure::from_raw(3)));
        assert_eq!(Pressure::from_pa_f64(-25.0), Some(Pressure::from_raw(-3)));
        assert_eq!(
            Pressure::from_pa_f64(12_344.9),
            Some(Pressure::from_raw(1234))
        );
    }

    #[test]
    fn node_ids() {
        assert_eq!(NodeId::new(15).map(NodeId::get), Some(15));
        assert_eq!(NodeId::new(16), None);
    }

    #[test]
    fn mode_codes() {
        for m in [ChannelMode::Regulator, ChannelMode::ValvePair] {
            assert_eq!(ChannelMode::from_code(m.code()), Some(m));
        }
        assert_eq!(ChannelMode::from_code(2), None);
    }
}
