//! The virtual board: the board side of the protocol (firmware-proto/README.md section 6).

use crate::faults::RigFaults;
use softworm_firmware_proto::{
    Ack, AckStatus, BoardCapabilities, BoardFeatures, CHANNELS, CanDecoded, CanForm, CanFrame,
    CanFrames, ChannelCapabilities, ChannelMode, ChannelModes, Configure, DecodeError, Direction,
    EncodeError, Message, MsgType, NodeId, OVER_PRESSURE_TRIP_MS, OVER_PRESSURE_TRIP_PERCENT,
    PROTOCOL_VERSION_MAJOR, PROTOCOL_VERSION_MINOR, Pressure, RESET_KEY, STATUS_PERIOD_MS, Sample,
    SampleFlags, SetValves, Status, StatusFlags, VENT_ALL, Version, WATCHDOG_TIMEOUT_MS,
    decode_can, decode_can_any, encode_can, encode_can_checked,
};
use softworm_hal::{Command, MAX_CHANNELS, PressureRig};
use softworm_plant::{Plant, PlantConfig, PlantError, ValveConfig};

/// The rate (Hz) at which the virtual board reads the plant's sensors: the plant's sensor
/// rate is raised to this, so that samples at any protocol rate carry fresh readings.
pub const BOARD_SENSOR_RATE_HZ: f64 = 1000.0;

/// When the board falls behind by more than this many sample periods (a stalled caller), it
/// skips the missed measurements instead of sending them in a burst.
pub const MAX_SAMPLE_CATCH_UP: u64 = 50;

/// What the board is, as opposed to what the host configures.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoardConfig {
    /// CAN node id (used by [`VirtualBoard::handle_can_frame`] and for the frames the caller
    /// encodes).
    pub node: NodeId,
    /// Firmware version reported in [`Version`]: major, minor, patch.
    pub firmware: [u8; 3],
    /// The board's hardware pressure limit: `Configure.max_pressure` above it is answered
    /// `over_limit`.
    pub hardware_limit: Pressure,
    /// The highest sample rate the board sustains on its link (at most 1000); a `Configure`
    /// asking more is answered `bad_value`.
    pub max_sample_rate_hz: u16,
    /// Supply readings below this (Pa, gauge) set `SUPPLY_LOW`.
    pub supply_low_pa: f64,
    /// Per-channel hardware limits that override [`BoardConfig::hardware_limit`] (`None`:
    /// the board-wide limit).
    pub channel_limits: [Option<Pressure>; CHANNELS],
    /// The protocol minor version the board implements: 1 (this crate's, the default) or 0
    /// to emulate a 1.0 board (no capabilities, no Reset, no CAN check, the 1.0 clearing
    /// rule), so that hosts can be tested against both.
    pub protocol_minor: u8,
}

impl Default for BoardConfig {
    /// Node 0, firmware 0.2.0, protocol 1.1, 300 kPa hardware limit on every channel, 1000 Hz,
    /// supply low below 50 kPa.
    fn default() -> Self {
        BoardConfig {
            node: NodeId::from_low_bits(0),
            firmware: [0, 2, 0],
            hardware_limit: Pressure::from_pa(300_000),
            max_sample_rate_hz: 1000,
            supply_low_pa: 50e3,
            channel_limits: [None; CHANNELS],
            protocol_minor: PROTOCOL_VERSION_MINOR,
        }
    }
}

impl BoardConfig {
    /// This configuration as a protocol 1.0 board (firmware 0.1.0, as the 1.0 rig was).
    pub fn protocol_1_0(self) -> BoardConfig {
        BoardConfig {
            protocol_minor: 0,
            firmware: [0, 1, 0],
            ..self
        }
    }

    /// The hardware pressure limit of `channel`.
    pub fn channel_limit(&self, channel: usize) -> Pressure {
        self.channel_limits
            .get(channel)
            .copied()
            .flatten()
            .unwrap_or(self.hardware_limit)
    }

    /// Whether the board implements protocol 1.1 (capabilities, Reset, the CAN check).
    pub fn is_1_1(&self) -> bool {
        self.protocol_minor >= 1
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct ChannelState {
    /// Mode and `max_pressure` of the last accepted Configure.
    configured: Option<(ChannelMode, Pressure)>,
    vented: bool,
    setpoint_pa: f64,
    /// Since when the reading has been above 110 % of `max_pressure`.
    over_since_s: Option<f64>,
}

impl ChannelState {
    const RESET: ChannelState = ChannelState {
        configured: None,
        vented: true,
        setpoint_pa: 0.0,
        over_since_s: None,
    };
}

/// A virtual valve board: plays the board side of the softworm protocol exactly as
/// `firmware-proto/README.md` specifies, in front of a simulated [`Plant`].
///
/// Pure: no I/O and no clock. Time is the `now_s` argument (board time in seconds since the
/// board's reset; it must not go backwards — earlier values are taken as the latest one
/// seen). [`VirtualBoard::handle`] takes one decoded host message and returns what the board
/// sends in answer (after whatever [`VirtualBoard::tick`] would have sent up to `now_s`);
/// [`VirtualBoard::tick`] advances the plant and returns samples, Status messages and the
/// watchdog's and over-pressure trip's Status.
///
/// Mapping to the plant: each channel's set-point and vent bit become one
/// [`softworm_hal::Command`]; the plant's master supply valve closes when every channel is
/// vented, which is what the board's `SUPPLY_CLOSED` means (every path that closes the supply
/// vents every channel). Channel modes follow the plant's valves: a
/// [`ValveConfig::Regulator`] channel accepts only `regulator`, a [`ValveConfig::ValvePair`]
/// channel only `valve_pair` (and set-points on it, since the plant closes the loop). On a
/// valve pair, `SetValves` is approximated by a set-point: inlet only = supply pressure,
/// exhaust only = 0, both = supply x inlet / (inlet + exhaust), neither = hold the present
/// reading. An over-pressure trip vents every channel and closes the supply (the spec
/// allows venting all), so a stuck-open valve still empties.
#[derive(Clone, Debug)]
pub struct VirtualBoard {
    cfg: BoardConfig,
    plant: Plant,
    channels: usize,
    hw_modes: [ChannelMode; CHANNELS],
    ch: [ChannelState; CHANNELS],
    configured_since_reset: bool,
    supply_closed: bool,
    watchdog_armed: bool,
    /// Only WATCHDOG_TRIPPED and OVER_PRESSURE.
    latched: StatusFlags,
    rx_dropped: u16,
    status_seq: u16,
    sample_seq: u16,
    last_status: Option<(StatusFlags, u8)>,
    last_status_s: f64,
    sample_rate_hz: u16,
    sample_epoch_s: f64,
    sample_index: u64,
    latest: Option<softworm_hal::Sample>,
    now_s: f64,
    last_host_message_s: Option<f64>,
    vented_at_s: Option<f64>,
    over_pressure_at_s: Option<f64>,
    command: Command,
    /// The checked CAN form is in use (README section 5.7): set by a valid checked host
    /// frame, cleared by a plain `GetVersion`.
    can_checked: bool,
}

impl VirtualBoard {
    /// A board in front of a plant built from `plant` (with its sensor rate raised to
    /// [`BOARD_SENSOR_RATE_HZ`] and the plant-level faults of `faults` added), in the state
    /// after reset (section 6.1).
    pub fn new(
        cfg: BoardConfig,
        mut plant: PlantConfig,
        faults: &RigFaults,
    ) -> Result<VirtualBoard, PlantError> {
        plant.sensor.rate_hz = plant.sensor.rate_hz.max(BOARD_SENSOR_RATE_HZ);
        plant.faults.extend(faults.plant_faults());
        let hw_modes = std::array::from_fn(|i| match plant.segments.get(i).map(|s| s.valve) {
            Some(ValveConfig::ValvePair { .. }) => ChannelMode::ValvePair,
            _ => ChannelMode::Regulator,
        });
        let plant = Plant::new(plant)?;
        let channels = plant.channels().min(CHANNELS);
        let mut board = VirtualBoard {
            cfg,
            plant,
            channels,
            hw_modes,
            ch: [ChannelState::RESET; CHANNELS],
            configured_since_reset: false,
            supply_closed: true,
            watchdog_armed: false,
            latched: StatusFlags(0),
            rx_dropped: 0,
            status_seq: 0,
            sample_seq: 0,
            last_status: None,
            last_status_s: 0.0,
            sample_rate_hz: 0,
            sample_epoch_s: 0.0,
            sample_index: 0,
            latest: None,
            now_s: 0.0,
            last_host_message_s: None,
            vented_at_s: None,
            over_pressure_at_s: None,
            command: Command::VENT_ALL,
            can_checked: false,
        };
        board.poll_plant();
        Ok(board)
    }

    /// A board in front of [`PlantConfig::paper_worm`] (plant noise seeded with `faults.seed`).
    pub fn paper_worm(cfg: BoardConfig, faults: &RigFaults) -> Result<VirtualBoard, PlantError> {
        let mut plant = PlantConfig::paper_worm();
        plant.seed = faults.seed;
        VirtualBoard::new(cfg, plant, faults)
    }

    /// The board's configuration.
    pub fn config(&self) -> &BoardConfig {
        &self.cfg
    }

    /// The plant behind the board (ground truth for tests: `plant().truth()`).
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// Pressure channels the board has (the plant's, at most 4).
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// The `Version` the board sends in answer to `GetVersion` with this seq.
    pub fn version(&self, seq: u16) -> Version {
        Version {
            seq,
            protocol_major: PROTOCOL_VERSION_MAJOR,
            protocol_minor: self.cfg.protocol_minor,
            firmware_major: self.cfg.firmware[0],
            firmware_minor: self.cfg.firmware[1],
            firmware_patch: self.cfg.firmware[2],
            channels: self.channels as u8,
        }
    }

    /// The capabilities the board reports to `GetCapabilities` with this seq (1.1): the
    /// board message and one channel message per channel.
    pub fn capabilities(&self, seq: u16) -> (BoardCapabilities, Vec<ChannelCapabilities>) {
        let board = BoardCapabilities {
            seq,
            max_sample_rate_hz: self.cfg.max_sample_rate_hz.min(1000),
            // The plant has no vacuum source.
            vacuum_limit: Pressure::ZERO,
            features: BoardFeatures::CAN_CHECK,
        };
        let channels = (0..self.channels)
            .map(|c| ChannelCapabilities {
                seq,
                channel: c as u8,
                modes: match self.hw_modes[c] {
                    ChannelMode::Regulator => ChannelModes::REGULATOR,
                    // The plant closes the loop on valve pairs, so they take set-points.
                    ChannelMode::ValvePair => {
                        ChannelModes::VALVE_PAIR.with(ChannelModes::CLOSED_LOOP)
                    }
                },
                max_pressure: self.cfg.channel_limit(c),
            })
            .collect();
        (board, channels)
    }

    /// Whether the board is using the checked CAN form (README section 5.7).
    pub fn can_check_active(&self) -> bool {
        self.can_checked
    }

    /// Encodes one board message for the CAN bus in the form in use: checked while
    /// [`VirtualBoard::can_check_active`], except `Version`, which is always plain.
    pub fn encode_can_out(&self, msg: &Message) -> Result<CanFrames, EncodeError> {
        if self.can_checked {
            match encode_can_checked(msg, self.cfg.node) {
                Err(EncodeError::NoCheckedForm { .. }) => encode_can(msg, self.cfg.node),
                r => r,
            }
        } else {
            encode_can(msg, self.cfg.node)
        }
    }

    /// The status flags now.
    pub fn status_flags(&self) -> StatusFlags {
        let mut f = self.latched;
        let latest = self.latest.as_ref();
        let sensor_fault = (0..self.channels).any(|c| {
            self.ch[c].configured.is_some() && latest.is_none_or(|s| s.pressure_pa[c].is_none())
        });
        if sensor_fault {
            f = f.with(StatusFlags::SENSOR_FAULT);
        }
        if latest
            .and_then(|s| s.supply_pa)
            .is_some_and(|p| p < self.cfg.supply_low_pa)
        {
            f = f.with(StatusFlags::SUPPLY_LOW);
        }
        if self.supply_closed {
            f = f.with(StatusFlags::SUPPLY_CLOSED);
        }
        if !self.configured_since_reset {
            f = f.with(StatusFlags::UNCONFIGURED);
        }
        f
    }

    /// Bit `i` set: channel `i` is vented.
    pub fn vented_mask(&self) -> u8 {
        (0..self.channels)
            .filter(|&c| self.ch[c].vented)
            .fold(0, |m, c| m | 1 << c)
    }

    /// Frames dropped since reset (saturating).
    pub fn rx_dropped(&self) -> u16 {
        self.rx_dropped
    }

    /// The sample rate in force (Hz; 0 = no samples).
    pub fn sample_rate_hz(&self) -> u16 {
        self.sample_rate_hz
    }

    /// Whether the watchdog is armed (a Configure has been accepted since reset).
    pub fn watchdog_armed(&self) -> bool {
        self.watchdog_armed
    }

    /// Board time of the last decoded host message (what restarts the watchdog).
    pub fn last_host_message_s(&self) -> Option<f64> {
        self.last_host_message_s
    }

    /// Board time at which the watchdog last tripped and vented everything.
    pub fn vented_at_s(&self) -> Option<f64> {
        self.vented_at_s
    }

    /// Board time at which the over-pressure rule last tripped.
    pub fn over_pressure_at_s(&self) -> Option<f64> {
        self.over_pressure_at_s
    }

    /// The latest board time seen.
    pub fn now_s(&self) -> f64 {
        self.now_s
    }

    /// The command the plant is executing.
    pub fn plant_command(&self) -> &Command {
        &self.command
    }

    /// Advances the board and the plant to `now_s`; returns what the board sends meanwhile:
    /// the Status after reset (first call), samples at the configured rate, a Status at once
    /// when the flags or the vented mask change (watchdog, over-pressure, live faults) and
    /// at least every 1000 ms.
    pub fn tick(&mut self, now_s: f64) -> Vec<Message> {
        let mut out = Vec::new();
        self.tick_into(now_s, &mut out);
        out
    }

    fn tick_into(&mut self, now_s: f64, out: &mut Vec<Message>) {
        let now = if now_s.is_finite() {
            now_s.max(self.now_s)
        } else {
            self.now_s
        };
        if self.last_status.is_none() {
            self.send_status(out);
        }
        if self.sample_rate_hz > 0 {
            let period = 1.0 / f64::from(self.sample_rate_hz);
            loop {
                let t = self.sample_epoch_s + self.sample_index as f64 * period;
                if t > now + 1e-9 {
                    break;
                }
                if now - t > MAX_SAMPLE_CATCH_UP as f64 * period {
                    self.sample_index = ((now - self.sample_epoch_s) / period).floor() as u64;
                    continue;
                }
                self.advance_to(t, out);
                out.push(Message::Sample(self.sample(t)));
                self.sample_index += 1;
            }
        }
        self.advance_to(now, out);
        if now - self.last_status_s >= f64::from(STATUS_PERIOD_MS) * 1e-3 - 1e-9 {
            self.send_status(out);
        }
    }

    /// Handles one decoded message received at `now_s`: first what [`VirtualBoard::tick`]
    /// sends up to `now_s`, then the `Ack` (and the `Version` / `Status` a `GetVersion` /
    /// `GetStatus` asks for, and a `Status` if the message changed the flags or vented mask).
    /// Board messages (an echo) are not answered, only counted in `rx_dropped`.
    pub fn handle(&mut self, now_s: f64, msg: &Message) -> Vec<Message> {
        let mut out = self.tick(now_s);
        if msg.direction() == Direction::BoardToHost {
            self.count_dropped();
            return out;
        }
        if !self.cfg.is_1_1() && msg.msg_type().since_1_1() {
            // A 1.0 board does not know the type: a decode failure (section 6.2).
            self.count_dropped();
            out.push(Message::Ack(Ack {
                seq: msg.seq(),
                acked_type: msg.msg_type().code(),
                status: AckStatus::BAD_MESSAGE,
            }));
            return out;
        }
        let now = self.now_s;
        self.last_host_message_s = Some(now);
        let status = self.apply(now, msg);
        out.push(Message::Ack(Ack {
            seq: msg.seq(),
            acked_type: msg.msg_type().code(),
            status,
        }));
        match msg {
            Message::GetVersion(g) => out.push(Message::Version(self.version(g.seq))),
            Message::GetStatus(_) => self.send_status(&mut out),
            Message::GetCapabilities(g) => {
                let (board, channels) = self.capabilities(g.seq);
                out.push(Message::BoardCapabilities(board));
                out.extend(channels.into_iter().map(Message::ChannelCapabilities));
            }
            Message::Reset(_) if status.is_ok() => self.reset(&mut out),
            _ => {}
        }
        self.update_plant_command();
        self.status_if_changed(&mut out);
        out
    }

    /// Handles a frame that did not decode (section 6.2): counted in `rx_dropped`, answered
    /// with the Ack of [`DecodeError::nack`] if its header is trustworthy, silently dropped
    /// otherwise. Does not feed the watchdog.
    pub fn handle_decode_error(&mut self, now_s: f64, err: &DecodeError) -> Vec<Message> {
        let mut out = self.tick(now_s);
        self.count_dropped();
        if let Some(nack) = err.nack() {
            out.push(Message::Ack(nack));
        }
        out
    }

    /// Handles one outcome of a serial decoder
    /// ([`softworm_firmware_proto::SerialDecoder::feed`]).
    pub fn handle_serial(
        &mut self,
        now_s: f64,
        decoded: &Result<Message, DecodeError>,
    ) -> Vec<Message> {
        match decoded {
            Ok(m) => self.handle(now_s, m),
            Err(e) => self.handle_decode_error(now_s, e),
        }
    }

    /// Handles one CAN frame from the bus (section 5.5): frames for other nodes and frames
    /// of board kinds are ignored without counting; the board's own frames are decoded and
    /// handled, or counted and answered `bad_message` / `bad_value` as the spec says.
    ///
    /// A 1.1 board takes either CAN form (section 5.7): a checked frame whose check fails is
    /// dropped silently and counted; a valid checked frame turns the checked form on (the
    /// replies and every later board frame are checked), a plain `GetVersion` turns it off,
    /// and while it is on other plain frames (a host kind at its plain DLC, whether it decodes
    /// or not) are dropped silently and counted. Frames in neither form (an unknown kind, a
    /// DLC neither plain nor checked) are answered `bad_message` in either form. A 1.0 board
    /// decodes the 1.0 form only.
    pub fn handle_can_frame(&mut self, now_s: f64, frame: &CanFrame) -> Vec<Message> {
        let board_kind = MsgType::from_code(frame.kind())
            .is_some_and(|t| t.direction() == Direction::BoardToHost);
        if frame.node() != self.cfg.node || board_kind {
            return self.tick(now_s);
        }
        let decoded = if self.cfg.is_1_1() {
            decode_can_any(frame)
        } else {
            decode_can(frame).map(|(n, d)| (n, d, CanForm::Plain))
        };
        match decoded {
            Ok((_, CanDecoded::Message(m), form)) => {
                match form {
                    CanForm::Checked => self.can_checked = true,
                    _ if matches!(m, Message::GetVersion(_)) => self.can_checked = false,
                    _ if self.can_checked => {
                        let out = self.tick(now_s);
                        self.count_dropped();
                        return out;
                    }
                    _ => {}
                }
                self.handle(now_s, &m)
            }
            // A sample part is a board kind, filtered above.
            Ok((_, CanDecoded::SamplePart(_), _)) => self.tick(now_s),
            // Rule 5 of section 5.7 covers a plain frame that fails to decode as well (a plain
            // Configure with an undefined mode): while checked it may be a checked Configure,
            // kind 0x1B, with one identifier bit flipped to 0x0B, whose answer the host would
            // take for the answer to its Configure (same seq, same acked_type 0x0B).
            Err(_) if self.can_checked && is_plain_host_frame(frame) => {
                let out = self.tick(now_s);
                self.count_dropped();
                out
            }
            Err(e) => self.handle_decode_error(now_s, &e),
        }
    }

    fn count_dropped(&mut self) {
        self.rx_dropped = self.rx_dropped.saturating_add(1);
    }

    fn poll_plant(&mut self) {
        if let Ok(Some(s)) = self.plant.poll() {
            self.latest = Some(s);
        }
    }

    /// Advances the plant to `t`, then runs the watchdog and the over-pressure rule at `t`.
    fn advance_to(&mut self, t: f64, out: &mut Vec<Message>) {
        let dt = t - self.plant.time_s();
        if dt > 0.0 {
            self.plant.advance(dt);
        }
        self.now_s = self.now_s.max(t);
        self.poll_plant();
        self.check_watchdog(t);
        self.check_over_pressure(t);
        self.status_if_changed(out);
    }

    fn check_watchdog(&mut self, t: f64) {
        if !self.watchdog_armed || self.latched.contains(StatusFlags::WATCHDOG_TRIPPED) {
            return;
        }
        let Some(last) = self.last_host_message_s else {
            return;
        };
        if t - last >= f64::from(WATCHDOG_TIMEOUT_MS) * 1e-3 - 1e-9 {
            self.vent_all();
            self.latched = self.latched.with(StatusFlags::WATCHDOG_TRIPPED);
            self.vented_at_s = Some(t);
            self.update_plant_command();
        }
    }

    fn check_over_pressure(&mut self, t: f64) {
        let Some(latest) = self.latest else { return };
        let mut trip = false;
        for c in 0..self.channels {
            let st = &mut self.ch[c];
            let over = match (st.configured, latest.pressure_pa[c]) {
                (Some((_, max)), Some(p)) => {
                    let max_pa = max.to_pa_f64().unwrap_or(f64::INFINITY);
                    p > max_pa * f64::from(OVER_PRESSURE_TRIP_PERCENT) / 100.0
                }
                _ => false,
            };
            if !over {
                st.over_since_s = None;
                continue;
            }
            let since = *st.over_since_s.get_or_insert(t);
            if t - since >= f64::from(OVER_PRESSURE_TRIP_MS) * 1e-3 - 1e-9 {
                trip = true;
            }
        }
        if trip && !self.latched.contains(StatusFlags::OVER_PRESSURE) {
            self.vent_all();
            self.latched = self.latched.with(StatusFlags::OVER_PRESSURE);
            self.over_pressure_at_s = Some(t);
            self.update_plant_command();
        }
    }

    fn vent_all(&mut self) {
        for st in &mut self.ch[..self.channels] {
            st.vented = true;
            st.setpoint_pa = 0.0;
        }
        self.supply_closed = true;
    }

    fn update_plant_command(&mut self) {
        let mut cmd = Command {
            setpoint_pa: [0.0; MAX_CHANNELS],
            vent_mask: !((1u16 << self.channels) - 1) as u8,
        };
        for c in 0..self.channels {
            if self.ch[c].vented {
                cmd.vent_mask |= 1 << c;
            } else {
                cmd.setpoint_pa[c] = self.ch[c].setpoint_pa;
            }
        }
        if cmd != self.command {
            self.command = cmd;
            // The plant accepts every command.
            let _ = self.plant.send(&cmd);
        }
    }

    fn send_status(&mut self, out: &mut Vec<Message>) {
        let flags = self.status_flags();
        let vented = self.vented_mask();
        out.push(Message::Status(Status {
            seq: self.status_seq,
            flags,
            vented_mask: vented,
            rx_dropped: self.rx_dropped,
        }));
        self.status_seq = self.status_seq.wrapping_add(1);
        self.last_status = Some((flags, vented));
        self.last_status_s = self.now_s;
    }

    fn status_if_changed(&mut self, out: &mut Vec<Message>) {
        if self.last_status != Some((self.status_flags(), self.vented_mask())) {
            self.send_status(out);
        }
    }

    fn sample(&mut self, t: f64) -> Sample {
        let latest = self.latest;
        let mut pressures = [Pressure::NONE; CHANNELS];
        for (c, p) in pressures.iter_mut().enumerate().take(self.channels) {
            *p = latest
                .and_then(|s| s.pressure_pa[c])
                .and_then(Pressure::from_pa_f64)
                .unwrap_or(Pressure::NONE);
        }
        let mut flags = SampleFlags::default();
        if latest.is_some_and(|s| s.tip_contact) {
            flags = flags.with(SampleFlags::TIP_CONTACT);
        }
        if self.status_flags().intersects(StatusFlags::FAULTS) {
            flags = flags.with(SampleFlags::FAULT);
        }
        let s = Sample {
            seq: self.sample_seq,
            board_time_us: ((t * 1e6).round() as u64) as u32,
            pressures,
            supply: latest
                .and_then(|s| s.supply_pa)
                .and_then(Pressure::from_pa_f64)
                .unwrap_or(Pressure::NONE),
            flags,
        };
        self.sample_seq = self.sample_seq.wrapping_add(1);
        s
    }

    fn faulted(&self) -> bool {
        self.latched
            .intersects(StatusFlags::WATCHDOG_TRIPPED.with(StatusFlags::OVER_PRESSURE))
    }

    /// The checks of section 6.4 for one set-point; `Ok(pa)` when it may be applied.
    fn check_setpoint(&self, channel: usize, sp: Pressure) -> Result<f64, AckStatus> {
        if channel >= self.channels {
            return Err(AckStatus::BAD_CHANNEL);
        }
        let Some(pa) = sp.to_pa_f64() else {
            return Err(AckStatus::BAD_VALUE);
        };
        let Some((_mode, max)) = self.ch[channel].configured else {
            return Err(AckStatus::NOT_CONFIGURED);
        };
        // Both modes take set-points: the plant closes the loop on valve pairs.
        if self.faulted() {
            return Err(AckStatus::FAULTED);
        }
        // No vacuum source: nothing below 0.
        if sp.raw() < 0 || sp > max {
            return Err(AckStatus::OVER_LIMIT);
        }
        Ok(pa)
    }

    fn apply_setpoint(&mut self, channel: usize, pa: f64) {
        let st = &mut self.ch[channel];
        st.setpoint_pa = pa;
        st.vented = false;
        self.supply_closed = false;
    }

    fn configure(&mut self, now: f64, c: &Configure) -> AckStatus {
        let ch = usize::from(c.channel);
        if ch >= self.channels {
            return AckStatus::BAD_CHANNEL;
        }
        if c.mode != self.hw_modes[ch] {
            return AckStatus::WRONG_MODE;
        }
        if c.max_pressure.is_none() || c.max_pressure.raw() <= 0 {
            return AckStatus::BAD_VALUE;
        }
        if c.max_pressure > self.cfg.channel_limit(ch) {
            return AckStatus::OVER_LIMIT;
        }
        if c.sample_rate_hz > self.cfg.max_sample_rate_hz.min(1000) {
            return AckStatus::BAD_VALUE;
        }
        self.ch[ch] = ChannelState {
            configured: Some((c.mode, c.max_pressure)),
            ..ChannelState::RESET
        };
        if c.sample_rate_hz != self.sample_rate_hz {
            self.sample_rate_hz = c.sample_rate_hz;
            self.sample_epoch_s = now;
            self.sample_index = 0;
        }
        self.configured_since_reset = true;
        self.latched = StatusFlags(self.latched.0 & !StatusFlags::WATCHDOG_TRIPPED.0);
        self.watchdog_armed = true;
        AckStatus::OK
    }

    fn set_valves(&mut self, v: &SetValves) -> AckStatus {
        let ch = usize::from(v.channel);
        if ch >= self.channels {
            return AckStatus::BAD_CHANNEL;
        }
        let Some((mode, _)) = self.ch[ch].configured else {
            return AckStatus::NOT_CONFIGURED;
        };
        if mode != ChannelMode::ValvePair {
            return AckStatus::WRONG_MODE;
        }
        if self.faulted() {
            return AckStatus::FAULTED;
        }
        let supply = self.plant.config().supply_pa;
        let (i, e) = (f64::from(v.inlet_duty), f64::from(v.exhaust_duty));
        let pa = match (v.inlet_duty, v.exhaust_duty) {
            (0, 0) => self
                .latest
                .and_then(|s| s.pressure_pa[ch])
                .unwrap_or(0.0)
                .max(0.0),
            _ => supply * i / (i + e),
        };
        self.apply_setpoint(ch, pa);
        AckStatus::OK
    }

    fn apply(&mut self, now: f64, msg: &Message) -> AckStatus {
        match msg {
            Message::Configure(c) => self.configure(now, c),
            Message::SetPressure(s) => {
                let ch = usize::from(s.channel);
                match self.check_setpoint(ch, s.setpoint) {
                    Ok(pa) => {
                        self.apply_setpoint(ch, pa);
                        AckStatus::OK
                    }
                    Err(e) => e,
                }
            }
            Message::SetPressures(s) => {
                let mut apply = [None; CHANNELS];
                for (c, sp) in s.setpoints.iter().enumerate() {
                    if sp.is_none() {
                        continue;
                    }
                    match self.check_setpoint(c, *sp) {
                        Ok(pa) => apply[c] = Some(pa),
                        Err(e) => return e,
                    }
                }
                for (c, pa) in apply.iter().enumerate() {
                    if let Some(pa) = pa {
                        self.apply_setpoint(c, *pa);
                    }
                }
                AckStatus::OK
            }
            Message::SetValves(v) => self.set_valves(v),
            Message::Vent(v) => {
                for c in 0..self.channels {
                    if v.mask & (1 << c) != 0 {
                        self.ch[c].vented = true;
                        self.ch[c].setpoint_pa = 0.0;
                    }
                }
                if v.mask == VENT_ALL {
                    self.supply_closed = true;
                }
                AckStatus::OK
            }
            Message::ClearFaults(_) => {
                self.latched = StatusFlags(self.latched.0 & !StatusFlags::WATCHDOG_TRIPPED.0);
                let back = if self.cfg.is_1_1() {
                    self.pressures_back_1_1()
                } else {
                    self.pressures_back()
                };
                if self.latched.contains(StatusFlags::OVER_PRESSURE) && back {
                    self.latched = StatusFlags(self.latched.0 & !StatusFlags::OVER_PRESSURE.0);
                }
                self.watchdog_armed = self.configured_since_reset;
                AckStatus::OK
            }
            Message::Heartbeat(_)
            | Message::GetStatus(_)
            | Message::GetVersion(_)
            | Message::GetCapabilities(_) => AckStatus::OK,
            Message::Reset(r) if r.key != RESET_KEY => AckStatus::BAD_VALUE,
            // Applied after the Ack (section 6.10).
            Message::Reset(_) => AckStatus::OK,
            // Board messages are filtered out before this.
            Message::Sample(_)
            | Message::Ack(_)
            | Message::Status(_)
            | Message::Version(_)
            | Message::BoardCapabilities(_)
            | Message::ChannelCapabilities(_) => AckStatus::BAD_MESSAGE,
        }
    }

    /// `Reset` (1.1, section 6.10): the state after reset of section 6.1, then its Status.
    /// The plant stays as it is (the board's reset does not empty the segments; venting
    /// does), and so does the CAN form in use (it belongs to the link).
    fn reset(&mut self, out: &mut Vec<Message>) {
        self.ch = [ChannelState::RESET; CHANNELS];
        self.configured_since_reset = false;
        self.supply_closed = true;
        self.watchdog_armed = false;
        self.latched = StatusFlags(0);
        self.rx_dropped = 0;
        self.status_seq = 0;
        self.sample_seq = 0;
        self.sample_rate_hz = 0;
        self.sample_index = 0;
        self.last_host_message_s = None;
        self.update_plant_command();
        self.send_status(out);
    }

    /// The 1.1 clearing rule (section 6.8): every configured channel reads at or below its
    /// `max_pressure`, or has no valid reading and is vented (its dump valve is open, so it
    /// cannot build pressure); unconfigured channels do not count.
    fn pressures_back_1_1(&self) -> bool {
        (0..self.channels).all(|c| match self.ch[c].configured {
            None => true,
            Some((_, max)) => match self.latest.and_then(|s| s.pressure_pa[c]) {
                Some(p) => max.to_pa_f64().is_some_and(|m| p <= m),
                None => self.ch[c].vented,
            },
        })
    }

    /// The 1.0 clearing rule as the 1.0 rig implemented it: every configured channel reads at
    /// or below its `max_pressure` (a channel without a valid reading does not count as back,
    /// which is gap 1 of issue 7: such a board stays faulted until power-cycled).
    fn pressures_back(&self) -> bool {
        (0..self.channels).all(|c| match self.ch[c].configured {
            None => true,
            Some((_, max)) => self
                .latest
                .and_then(|s| s.pressure_pa[c])
                .zip(max.to_pa_f64())
                .is_some_and(|(p, m)| p <= m),
        })
    }
}

/// Whether `frame` has the shape of a plain (1.0) host frame: a host kind at exactly its plain
/// DLC (README section 5.7, rule 5).
fn is_plain_host_frame(frame: &CanFrame) -> bool {
    MsgType::from_code(frame.kind())
        .is_some_and(|t| t.direction() == Direction::HostToBoard && t.can_len() == Some(frame.len))
}
