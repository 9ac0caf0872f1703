//! The pipe between `wormd` and its iceoryx2 relay process: length-prefixed frames carrying
//! the payloads field by field, little-endian (pure: no I/O beyond `Read`/`Write`).
//!
//! The relay holds iceoryx2's shared memory, which any process of the same user can corrupt;
//! so everything that comes back from it is checked here before the daemon believes it
//! (kinds, lengths, a bounded frame size), and a malformed frame is an error, never a panic.

use crate::payload::{Command, EventWire, MAX_SEGMENTS, Reply, SegmentWire, WormState};
use std::io::{self, Read, Write};

/// Largest frame body (bytes): a state is 984.
pub const MAX_FRAME: usize = 4096;

/// What crosses the pipe.
#[derive(Clone, Debug, PartialEq)]
pub enum Frame {
    /// Daemon -> relay, first: the service prefix and the publishing rate.
    Hello {
        /// Service-name prefix.
        prefix: String,
    },
    /// Relay -> daemon: the services are up; the relay's iceoryx2 node id (digits), so that
    /// what it leaves can be removed if it dies.
    Ready {
        /// Its node's id.
        node: String,
    },
    /// Relay -> daemon: the services could not be created (why; the relay exits).
    Failed(String),
    /// Daemon -> relay: a state to publish.
    State(Box<WormState>),
    /// Daemon -> relay: an event to publish.
    Event(Box<EventWire>),
    /// Relay -> daemon: a request (its id in the relay, the command).
    Request(u64, Command),
    /// Daemon -> relay: the reply to request `id`.
    Reply(u64, Box<Reply>),
}

const HELLO: u8 = 1;
const READY: u8 = 2;
const FAILED: u8 = 3;
const STATE: u8 = 4;
const EVENT: u8 = 5;
const REQUEST: u8 = 6;
const REPLY: u8 = 7;

struct W(Vec<u8>);

impl W {
    fn u8(&mut self, v: u8) {
        self.0.push(v);
    }
    fn u16(&mut self, v: u16) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn bytes(&mut self, v: &[u8]) {
        self.0.extend_from_slice(v);
    }
}

struct R<'a>(&'a [u8]);

fn short() -> io::Error {
    io::Error::new(io::ErrorKind::InvalidData, "truncated frame")
}

impl R<'_> {
    fn take<const N: usize>(&mut self) -> io::Result<[u8; N]> {
        if self.0.len() < N {
            return Err(short());
        }
        let (a, b) = self.0.split_at(N);
        self.0 = b;
        let mut out = [0; N];
        out.copy_from_slice(a);
        Ok(out)
    }
    fn u8(&mut self) -> io::Result<u8> {
        Ok(self.take::<1>()?[0])
    }
    fn u16(&mut self) -> io::Result<u16> {
        Ok(u16::from_le_bytes(self.take()?))
    }
    fn u32(&mut self) -> io::Result<u32> {
        Ok(u32::from_le_bytes(self.take()?))
    }
    fn u64(&mut self) -> io::Result<u64> {
        Ok(u64::from_le_bytes(self.take()?))
    }
    fn f64(&mut self) -> io::Result<f64> {
        Ok(f64::from_le_bytes(self.take()?))
    }
    fn done(&self) -> io::Result<()> {
        if self.0.is_empty() {
            Ok(())
        } else {
            Err(io::Error::new(
                io::ErrorKind::InvalidData,
                "trailing bytes in a frame",
            ))
        }
    }
}

fn put_state(w: &mut W, s: &WormState) {
    w.u64(s.sequence);
    w.u64(s.unix_ns);
    w.f64(s.time_s);
    w.f64(s.distance_m);
    w.f64(s.goal_distance_m);
    w.u64(s.goal_id);
    w.u32(s.cycles);
    w.u32(s.flags);
    w.u8(s.lifecycle);
    w.u8(s.segment_count);
    for g in &s.segments {
        w.f64(g.pressure_pa);
        w.f64(g.setpoint_pa);
        w.f64(g.max_pressure_pa);
        w.f64(g.stretch);
        w.f64(g.diameter_m);
        w.f64(g.twist_rad);
        w.u8(g.vented);
        w.u8(g.contact);
    }
    w.bytes(&s.mode);
    w.bytes(&s.stage);
    w.bytes(&s.fault);
    w.bytes(&s.link);
    w.u32(s.health_flags);
    w.u32(s.loop_stalls);
    w.f64(s.loop_longest_s);
    w.u64(s.loop_overruns);
    w.u8(s.recording);
    w.bytes(&s.surface_state);
    for r in s.surface_restarts {
        w.u16(r);
    }
    w.bytes(&s.health);
}

fn get_state(r: &mut R) -> io::Result<WormState> {
    let mut s = WormState {
        sequence: r.u64()?,
        unix_ns: r.u64()?,
        time_s: r.f64()?,
        distance_m: r.f64()?,
        goal_distance_m: r.f64()?,
        goal_id: r.u64()?,
        cycles: r.u32()?,
        flags: r.u32()?,
        lifecycle: r.u8()?,
        segment_count: r.u8()?,
        ..WormState::default()
    };
    for g in s.segments.iter_mut().take(MAX_SEGMENTS) {
        *g = SegmentWire {
            pressure_pa: r.f64()?,
            setpoint_pa: r.f64()?,
            max_pressure_pa: r.f64()?,
            stretch: r.f64()?,
            diameter_m: r.f64()?,
            twist_rad: r.f64()?,
            vented: r.u8()?,
            contact: r.u8()?,
            reserved: [0; 6],
        };
    }
    s.mode = r.take()?;
    s.stage = r.take()?;
    s.fault = r.take()?;
    s.link = r.take()?;
    s.health_flags = r.u32()?;
    s.loop_stalls = r.u32()?;
    s.loop_longest_s = r.f64()?;
    s.loop_overruns = r.u64()?;
    s.recording = r.u8()?;
    s.surface_state = r.take()?;
    for x in s.surface_restarts.iter_mut() {
        *x = r.u16()?;
    }
    s.health = r.take()?;
    Ok(s)
}

fn put_command(w: &mut W, c: &Command) {
    w.u32(c.kind);
    w.u32(c.segment);
    w.u64(c.session);
    w.f64(c.value);
    w.f64(c.value2);
    w.u32(c.count);
}

fn get_command(r: &mut R) -> io::Result<Command> {
    Ok(Command {
        kind: r.u32()?,
        segment: r.u32()?,
        session: r.u64()?,
        value: r.f64()?,
        value2: r.f64()?,
        count: r.u32()?,
        reserved: 0,
    })
}

impl Frame {
    /// The frame's bytes: kind (u8), body length (u32 LE), body.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = W(Vec::with_capacity(1024));
        let kind = match self {
            Frame::Hello { prefix } => {
                w.bytes(prefix.as_bytes());
                HELLO
            }
            Frame::Ready { node } => {
                w.bytes(node.as_bytes());
                READY
            }
            Frame::Failed(why) => {
                w.bytes(why.as_bytes());
                FAILED
            }
            Frame::State(s) => {
                put_state(&mut w, s);
                STATE
            }
            Frame::Event(e) => {
                w.u64(e.unix_ns);
                w.u8(e.warning);
                w.bytes(&e.text);
                EVENT
            }
            Frame::Request(id, c) => {
                w.u64(*id);
                put_command(&mut w, c);
                REQUEST
            }
            Frame::Reply(id, rep) => {
                w.u64(*id);
                w.u64(rep.goal_id);
                w.u8(rep.ok);
                w.bytes(&rep.message);
                REPLY
            }
        };
        let body = w.0;
        let mut out = Vec::with_capacity(body.len() + 5);
        out.push(kind);
        out.extend_from_slice(&(body.len() as u32).to_le_bytes());
        out.extend_from_slice(&body);
        out
    }

    /// A frame from its kind and body; malformed input is an error.
    pub fn decode(kind: u8, body: &[u8]) -> io::Result<Frame> {
        let mut r = R(body);
        let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
        let f = match kind {
            HELLO => return Ok(Frame::Hello { prefix: text(body) }),
            READY => return Ok(Frame::Ready { node: text(body) }),
            FAILED => return Ok(Frame::Failed(text(body))),
            STATE => Frame::State(Box::new(get_state(&mut r)?)),
            EVENT => Frame::Event(Box::new(EventWire {
                unix_ns: r.u64()?,
                warning: r.u8()?,
                reserved: [0; 7],
                text: r.take()?,
            })),
            REQUEST => {
                let id = r.u64()?;
                Frame::Request(id, get_command(&mut r)?)
            }
            REPLY => {
                let id = r.u64()?;
                Frame::Reply(
                    id,
                    Box::new(Reply {
                        goal_id: r.u64()?,
                        ok: r.u8()?,
                        reserved: [0; 7],
                        message: r.take()?,
                    }),
                )
            }
            k => {
                return Err(io::Error::new(
                    io::ErrorKind::InvalidData,
                    format!("unknown frame kind {k}"),
                ));
            }
        };
        r.done()?;
        Ok(f)
    }

    /// Reads one frame (blocking); `Ok(None)` at a clean end of the stream.
    pub fn read(input: &mut impl Read) -> io::Result<Option<Frame>> {
        let mut head = [0u8; 5];
        let mut got = 0;
        while got < head.len() {
            match input.read(&mut head[got..]) {
                Ok(0) if got == 0 => return Ok(None),
                Ok(0) => return Err(short()),
                Ok(n) => got += n,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e),
            }
        }
        let len = u32::from_le_bytes([head[1], head[2], head[3], head[4]]) as usize;
        if len > MAX_FRAME {
            return Err(io::Error::new(
                io::ErrorKind::InvalidData,
                format!("frame of {len} bytes (at most {MAX_FRAME})"),
            ));
        }
        let mut body = vec![0u8; len];
        input.read_exact(&mut body)?;
        Frame::decode(head[0], &body).map(Some)
    }

    /// Writes one frame.
    pub fn write(&self, out: &mut impl Write) -> io::Result<()> {
        out.write_all(&self.encode())?;
        out.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_frame_round_trips_and_garbage_is_an_error() {
        let mut s = WormState {
            sequence: 7,
            segment_count: 4,
            loop_longest_s: 2.5,
            surface_restarts: [1, 2, 3],
            ..WormState::default()
        };
        s.segments[3].setpoint_pa = 42e3;
        s.health[..4].copy_from_slice(b"ok!!");
        let frames = [
            Frame::Hello {
                prefix: "softworm".into(),
            },
            Frame::Ready {
                node: "1234".into(),
            },
            Frame::Failed("no".into()),
            Frame::State(Box::new(s)),
            Frame::Event(Box::new(EventWire::new(5, true, "fault"))),
            Frame::Request(9, Command::set_pressure(2, 40e3).in_session(3)),
            Frame::Reply(9, Box::new(Reply::new(true, "held", Some(4)))),
        ];
        for f in frames {
            let b = f.encode();
            let back = Frame::read(&mut &b[..]).unwrap().unwrap();
            assert_eq!(back, f);
            // Every truncation fails cleanly; so do trailing bytes.
            for n in 1..b.len() {
                assert!(Frame::read(&mut &b[..n]).is_err() || n < 5 && n == 0);
            }
        }
        let mut bad = Frame::Ready { node: "1".into() }.encode();
        bad[0] = 99;
        assert!(Frame::read(&mut &bad[..]).is_err());
        let huge = [STATE, 0xff, 0xff, 0xff, 0x7f];
        assert!(Frame::read(&mut &huge[..]).is_err(), "a bounded size");
        let mut trailing = Frame::Request(1, Command::new(crate::CommandKind::Vent)).encode();
        trailing.push(0);
        trailing[1] += 1;
        assert!(Frame::read(&mut &trailing[..]).is_err());
        assert_eq!(Frame::read(&mut &[][..]).unwrap(), None);
    }
}
