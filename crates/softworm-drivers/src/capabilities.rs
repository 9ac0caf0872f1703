//! What a protocol 1.1 board says it can do, and the check of a [`DriverConfig`] against it.

use crate::driver::DriverConfig;
use softworm_firmware_proto::{
    BoardCapabilities, BoardFeatures, ChannelCapabilities, ChannelMode, ChannelModes,
};

/// What one board channel's hardware can do (from its `ChannelCapabilities`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChannelCapability {
    /// The board channel, 0..=3.
    pub board_channel: u8,
    /// The hardware pressure limit (Pa, gauge): the highest `max_pressure` the board accepts.
    pub max_pressure_pa: f64,
    /// The channel can be a proportional regulator.
    pub regulator: bool,
    /// The channel can be an inlet/exhaust valve pair.
    pub valve_pair: bool,
    /// In valve-pair mode the board closes the loop (the channel takes set-points).
    pub closed_loop: bool,
}

/// What a protocol 1.1 board reported in answer to `GetCapabilities`.
#[derive(Clone, Debug, PartialEq)]
pub struct Capabilities {
    /// The highest sample rate the board sustains on its link (Hz).
    pub max_sample_rate_hz: u16,
    /// The lowest set-point the board accepts (Pa, gauge): 0 without a vacuum source.
    pub vacuum_limit_pa: f64,
    /// The board speaks the checked CAN form.
    pub can_check: bool,
    /// One entry per channel the board has, in channel order.
    pub channels: Vec<ChannelCapability>,
}

impl Capabilities {
    /// From the board message and the channel messages of one `GetCapabilities` answer.
    pub fn from_messages(board: &BoardCapabilities, channels: &[ChannelCapabilities]) -> Self {
        let mut chans: Vec<ChannelCapability> = channels
            .iter()
            .map(|c| ChannelCapability {
                board_channel: c.channel,
                max_pressure_pa: c.max_pressure.to_pa_f64().unwrap_or(0.0),
                regulator: c.modes.contains(ChannelModes::REGULATOR),
                valve_pair: c.modes.contains(ChannelModes::VALVE_PAIR),
                closed_loop: c.modes.contains(ChannelModes::CLOSED_LOOP),
            })
            .collect();
        chans.sort_by_key(|c| c.board_channel);
        chans.dedup_by_key(|c| c.board_channel);
        Capabilities {
            max_sample_rate_hz: board.max_sample_rate_hz,
            vacuum_limit_pa: board.vacuum_limit.to_pa_f64().unwrap_or(0.0).min(0.0),
            can_check: board.features.contains(BoardFeatures::CAN_CHECK),
            channels: chans,
        }
    }

    /// The capability of board channel `board_channel`, if the board has it.
    pub fn channel(&self, board_channel: u8) -> Option<&ChannelCapability> {
        self.channels
            .iter()
            .find(|c| c.board_channel == board_channel)
    }

    /// Whether `board_channel` supports `mode`.
    pub fn supports(&self, board_channel: u8, mode: ChannelMode) -> bool {
        self.channel(board_channel).is_some_and(|c| match mode {
            ChannelMode::Regulator => c.regulator,
            ChannelMode::ValvePair => c.valve_pair,
        })
    }
}

/// A [`DriverConfig`] asks for more than the board can do. Channel numbers are the
/// configuration's logical channels (`DriverConfig::channels[i]`); pressures are in Pa and
/// printed in kPa.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum CapabilityError {
    /// A channel's limit is above the board's hardware limit for its board channel.
    #[error(
        "channel {channel}: max_pressure {} kPa exceeds the board's hardware limit {} kPa \
         (board channel {board_channel}); lower the channel's limit to at most the board's",
        kpa(*requested_pa),
        kpa(*limit_pa)
    )]
    OverHardwareLimit {
        /// Logical channel.
        channel: usize,
        /// The board channel it is mapped to.
        board_channel: u8,
        /// The configured `max_pressure_pa`.
        requested_pa: f64,
        /// The board's hardware limit for that channel.
        limit_pa: f64,
    },
    /// A channel is mapped to a board channel the board does not have.
    #[error(
        "channel {channel}: board channel {board_channel} does not exist, the board has \
         {board_channels} channel(s) (0..={}); map the channel to one of those",
        board_channels.saturating_sub(1)
    )]
    NoSuchChannel {
        /// Logical channel.
        channel: usize,
        /// The board channel it is mapped to.
        board_channel: u8,
        /// How many channels the board has.
        board_channels: u8,
    },
    /// The driver drives regulator channels, and this board channel is not one.
    #[error(
        "channel {channel}: board channel {board_channel} cannot be a regulator (the driver \
         drives every channel as one); map the channel to a regulator channel"
    )]
    NotARegulator {
        /// Logical channel.
        channel: usize,
        /// The board channel it is mapped to.
        board_channel: u8,
    },
    /// The sample rate is above what the board sustains.
    #[error(
        "sample_rate_hz {requested_hz} exceeds the board's highest sample rate \
         {max_hz} Hz; lower it to at most {max_hz}"
    )]
    SampleRate {
        /// The configured rate.
        requested_hz: u16,
        /// The board's highest rate.
        max_hz: u16,
    },
}

/// Pa as kPa for messages: no decimals when whole, else one.
fn kpa(pa: f64) -> String {
    let k = pa / 1e3;
    if (k - k.round()).abs() < 1e-9 {
        format!("{k:.0}")
    } else {
        format!("{k:.1}")
    }
}

impl DriverConfig {
    /// Checks the configuration against a 1.0 board that has `board_channels` channels
    /// (from its `Version`): only the channel mapping can be checked.
    pub fn check_channel_count(&self, board_channels: u8) -> Result<(), CapabilityError> {
        for (i, c) in self.channels.iter().enumerate() {
            if c.board_channel >= board_channels {
                return Err(CapabilityError::NoSuchChannel {
                    channel: i,
                    board_channel: c.board_channel,
                    board_channels,
                });
            }
        }
        Ok(())
    }

    /// Checks the configuration against what a 1.1 board reported: every mapped board
    /// channel exists and can be a regulator, every channel's limit is within the board's
    /// hardware limit, the sample rate within the board's. The first problem is returned.
    pub fn check_capabilities(&self, caps: &Capabilities) -> Result<(), CapabilityError> {
        for (i, c) in self.channels.iter().enumerate() {
            let Some(hw) = caps.channel(c.board_channel) else {
                return Err(CapabilityError::NoSuchChannel {
                    channel: i,
                    board_channel: c.board_channel,
                    board_channels: caps.channels.len() as u8,
                });
            };
            if !hw.regulator {
                return Err(CapabilityError::NotARegulator {
                    channel: i,
                    board_channel: c.board_channel,
                });
            }
            // Compare what goes on the wire (10 Pa steps), not the raw float.
            let wire_pa = (c.max_pressure_pa / 10.0).round() * 10.0;
            if wire_pa > hw.max_pressure_pa {
                return Err(CapabilityError::OverHardwareLimit {
                    channel: i,
                    board_channel: c.board_channel,
                    requested_pa: c.max_pressure_pa,
                    limit_pa: hw.max_pressure_pa,
                });
            }
        }
        if self.sample_rate_hz > caps.max_sample_rate_hz {
            return Err(CapabilityError::SampleRate {
                requested_hz: self.sample_rate_hz,
                max_hz: caps.max_sample_rate_hz,
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::driver::ChannelConfig;
    use softworm_firmware_proto::Pressure;

    fn caps() -> Capabilities {
        let board = BoardCapabilities {
            seq: 1,
            max_sample_rate_hz: 500,
            vacuum_limit: Pressure::ZERO,
            features: BoardFeatures::CAN_CHECK,
        };
        let ch = |c: u8, kpa: i32, modes: ChannelModes| ChannelCapabilities {
            seq: 1,
            channel: c,
            modes,
            max_pressure: Pressure::from_pa(kpa * 1000),
        };
        Capabilities::from_messages(
            &board,
            &[
                ch(0, 300, ChannelModes::REGULATOR),
                ch(1, 300, ChannelModes::REGULATOR),
                ch(2, 120, ChannelModes::REGULATOR),
                ch(3, 200, ChannelModes::VALVE_PAIR),
            ],
        )
    }

    #[test]
    fn refusal_names_the_channel_and_both_numbers() {
        let cfg = DriverConfig::new(vec![
            ChannelConfig {
                board_channel: 0,
                max_pressure_pa: 100e3,
            },
            ChannelConfig {
                board_channel: 1,
                max_pressure_pa: 100e3,
            },
            ChannelConfig {
                board_channel: 2,
                max_pressure_pa: 150e3,
            },
        ]);
        let e = cfg.check_capabilities(&caps()).unwrap_err();
        assert_eq!(
            e,
            CapabilityError::OverHardwareLimit {
                channel: 2,
                board_channel: 2,
                requested_pa: 150e3,
                limit_pa: 120e3
            }
        );
        let text = e.to_string();
        assert!(
            text.starts_with(
                "channel 2: max_pressure 150 kPa exceeds the board's hardware limit 120 kPa"
            ),
            "{text}"
        );
        // At the limit is fine; 10 Pa above it is not.
        let mut ok = cfg.clone();
        ok.channels[2].max_pressure_pa = 120e3;
        assert_eq!(ok.check_capabilities(&caps()), Ok(()));
        ok.channels[2].max_pressure_pa = 120_010.0;
        assert!(ok.check_capabilities(&caps()).is_err());
    }

    #[test]
    fn missing_channels_modes_and_rates_are_refused() {
        let mut cfg = DriverConfig::uniform(1, 100e3);
        cfg.channels[0].board_channel = 3;
        assert!(matches!(
            cfg.check_capabilities(&caps()),
            Err(CapabilityError::NotARegulator {
                board_channel: 3,
                ..
            })
        ));
        let mut small = caps();
        small.channels.truncate(2);
        cfg.channels[0].board_channel = 2;
        let e = cfg.check_capabilities(&small).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("channel 0: board channel 2 does not exist, the board has 2"),
            "{e}"
        );
        assert_eq!(
            cfg.check_channel_count(2),
            Err(CapabilityError::NoSuchChannel {
                channel: 0,
                board_channel: 2,
                board_channels: 2
            })
        );
        let fast = DriverConfig::uniform(2, 100e3).with_sample_rate(1000);
        assert_eq!(
            fast.check_capabilities(&caps()),
            Err(CapabilityError::SampleRate {
                requested_hz: 1000,
                max_hz: 500
            })
        );
    }
}
