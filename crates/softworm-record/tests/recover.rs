//! Recovery of recordings cut off as SIGKILL leaves them (the sink holds exactly what was
//! written to it, no footer, a part of the open chunk) and of damaged ones: what was flushed
//! comes back, message for message, into a valid indexed file; nothing panics.

use proptest::prelude::*;
use softworm_record::{
    Attachment, FluidPressure, Header, Recorder, RecoverError, Time, decode, recover,
};
use std::collections::BTreeMap;
use std::io::{self, Cursor, Seek, SeekFrom, Write};
use std::sync::{Arc, Mutex};

/// A seekable sink whose bytes the test can look at while the recorder still owns it: the
/// "disk" a killed process leaves behind.
#[derive(Clone, Default)]
struct Disk(Arc<Mutex<Cursor<Vec<u8>>>>);

impl Disk {
    fn bytes(&self) -> Vec<u8> {
        self.0.lock().unwrap().get_ref().clone()
    }
}

impl Write for Disk {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.0.lock().unwrap().write(buf)
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

impl Seek for Disk {
    fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
        self.0.lock().unwrap().seek(pos)
    }
}

fn pressure(t_ns: u64, pa: f64) -> FluidPressure {
    FluidPressure {
        header: Header {
            stamp: Time::from_nanos(t_ns),
            frame_id: "rear anchor".into(),
        },
        fluid_pressure: pa,
        variance: 0.0,
    }
}

/// What a recording looked like on disk at the points it flushed.
struct Run {
    /// The bytes at the moment of the "kill" (never finished).
    killed: Vec<u8>,
    /// After each flush: (bytes on disk, messages written so far).
    flushes: Vec<(usize, u64)>,
    /// Messages written in all.
    written: u64,
}

/// Records `seconds` of a 1 kHz stream (two topics) with a 1 s flush interval and a config
/// attachment, and "kills" it: the recorder is leaked, so it never ends its chunk.
fn killed_run(seconds: f64) -> Run {
    let disk = Disk::default();
    let mut rec = Recorder::new(disk.clone())
        .unwrap()
        .with_flush_interval(Some(1_000_000_000));
    rec.metadata(
        "softworm.run",
        BTreeMap::from([("seed".to_string(), "1".to_string())]),
    )
    .unwrap();
    rec.attach(&Attachment::toml(
        "worm.toml",
        "[tube]\nbore_mm = 13.0\n",
        0,
    ))
    .unwrap();
    let p = rec
        .channel::<FluidPressure>("/softworm/rear_anchor/pressure")
        .unwrap();
    let s = rec
        .channel::<FluidPressure>("/softworm/rear_anchor/setpoint")
        .unwrap();
    let mut flushes = Vec::new();
    let mut written = 0u64;
    let n = (seconds * 1000.0) as u64;
    for i in 0..n {
        let t = i * 1_000_000;
        rec.write(p, t, &pressure(t, i as f64)).unwrap();
        rec.write(s, t, &pressure(t, -(i as f64))).unwrap();
        written += 2;
        if rec.flush_if_due(t).unwrap() {
            flushes.push((disk.bytes().len(), written));
        }
    }
    let killed = disk.bytes();
    std::mem::forget(rec);
    Run {
        killed,
        flushes,
        written,
    }
}

/// The messages of a valid, indexed file: (topic, sequence, log time, pressure).
fn messages(file: &[u8]) -> Vec<(String, u32, u64, f64)> {
    let summary = mcap::Summary::read(file)
        .expect("the recovered file reads")
        .expect("it has a summary");
    let stats = summary.stats.expect("and statistics");
    let out: Vec<_> = mcap::MessageStream::new(file)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            let msg: FluidPressure = decode(&m.data).unwrap();
            assert_eq!(msg.header.stamp.as_nanos(), m.log_time);
            (
                m.channel.topic.clone(),
                m.sequence,
                m.log_time,
                msg.fluid_pressure,
            )
        })
        .collect();
    assert_eq!(stats.message_count, out.len() as u64, "the index agrees");
    out
}

fn recovered(input: &[u8]) -> (softworm_record::RecoverReport, Vec<u8>) {
    let mut out = Cursor::new(Vec::new());
    let report = recover(input, &mut out).unwrap();
    (report, out.into_inner())
}

#[test]
fn a_killed_recording_gives_back_everything_flushed_and_nothing_else() {
    let run = killed_run(3.5);
    assert_eq!(run.flushes.len(), 3, "flushed at 1, 2 and 3 s");
    // Without a footer the seeking readers refuse the file.
    assert!(mcap::Summary::read(&run.killed).is_err());
    let (report, file) = recovered(&run.killed);
    let (_, flushed) = *run.flushes.last().unwrap();
    assert_eq!(report.messages, flushed, "{report}");
    assert!(flushed < run.written, "the open chunk was lost");
    assert!(!report.had_footer);
    assert_eq!(report.chunks, 3, "one chunk per flush interval");
    assert!(report.bytes_discarded > 0, "the unfinished chunk: {report}");
    assert!(
        report
            .damage
            .last()
            .unwrap()
            .why
            .contains("unfinished chunk"),
        "{report}"
    );
    assert_eq!((report.metadata, report.attachments), (1, 1));
    assert_eq!((report.schemas, report.channels), (1, 2));
    assert_eq!(report.profile, "ros2");

    let msgs = messages(&file);
    // Every message up to the last flush at t = 3.000 s, in order, each value as written.
    let pressure: Vec<_> = msgs.iter().filter(|m| m.0.ends_with("/pressure")).collect();
    assert_eq!(pressure.len() as u64, flushed / 2);
    for (i, m) in pressure.iter().enumerate() {
        assert_eq!((m.1, m.2, m.3), (i as u32, i as u64 * 1_000_000, i as f64));
    }
    assert_eq!(
        report.time_range_ns,
        Some((0, (flushed / 2 - 1) * 1_000_000))
    );

    // Metadata and the attachment are copied.
    let summary = mcap::Summary::read(&file).unwrap().unwrap();
    assert_eq!(summary.attachment_indexes.len(), 1);
    let a = mcap::read::attachment(&file, &summary.attachment_indexes[0]).unwrap();
    assert_eq!(a.name, "worm.toml");
    assert_eq!(&a.data[..], b"[tube]\nbore_mm = 13.0\n");
    let m = mcap::read::metadata(&file, &summary.metadata_indexes[0]).unwrap();
    assert_eq!(m.name, "softworm.run");
    assert_eq!(m.metadata["seed"], "1");
}

#[test]
fn a_complete_recording_is_copied_whole() {
    let mut rec = Recorder::new(Cursor::new(Vec::new())).unwrap();
    let p = rec
        .channel::<FluidPressure>("/softworm/extender/pressure")
        .unwrap();
    for i in 0..5000u64 {
        rec.write(p, i * 1000, &pressure(i * 1000, i as f64))
            .unwrap();
    }
    let original = rec.finish().unwrap().into_inner();
    let (report, file) = recovered(&original);
    assert!(report.had_footer, "{report}");
    assert_eq!(report.bytes_discarded, 0, "{report}");
    assert!(report.damage.is_empty());
    assert_eq!(messages(&file), messages(&original));
    // Recovering the recovered file changes nothing either.
    let (again, file2) = recovered(&file);
    assert_eq!(again.messages, 5000);
    assert_eq!(messages(&file2), messages(&original));
}

#[test]
fn a_damaged_chunk_in_the_middle_costs_that_chunk_only() {
    let run = killed_run(4.5);
    let mut bytes = run.killed.clone();
    // A byte of the second chunk's compressed data: the chunk starts where the first flush
    // left the file (after the first chunk and its message indexes), its header is 50 bytes.
    let (first_end, _) = run.flushes[0];
    let (_, second_count) = run.flushes[1];
    let target = first_end + 200;
    bytes[target] ^= 0x40;
    let (report, file) = recovered(&bytes);
    let per_chunk = second_count - run.flushes[0].1;
    assert_eq!(
        report.messages,
        run.flushes.last().unwrap().1 - per_chunk,
        "{report}"
    );
    assert_eq!(
        report.chunks_discarded, 2,
        "the damaged one, the unfinished one"
    );
    assert!(report.damage[0].why.contains("CRC"), "{report}");
    assert!(report.damage[0].offset < target as u64);
    let msgs = messages(&file);
    // The gap is exactly the second chunk: the messages after the flush at 1.000 s up to
    // and including the one at 2.000 s.
    let times: Vec<u64> = msgs
        .iter()
        .filter(|m| m.0.ends_with("/pressure"))
        .map(|m| m.2)
        .collect();
    assert!(
        times
            .iter()
            .all(|&t| !(1_001_000_000..=2_000_000_000).contains(&t))
    );
    assert!(times.contains(&1_000_000_000) && times.contains(&2_001_000_000));
    assert_eq!(times.len() as u64 * 2, report.messages);
}

#[test]
fn what_is_not_an_mcap_file_is_refused_with_the_reason() {
    for bad in [&b""[..], b"\x89MCA", b"PAR1\0\0\0\0\0\0\0\0", &[0u8; 100]] {
        let e = recover(bad, Cursor::new(Vec::new())).unwrap_err();
        assert!(matches!(e, RecoverError::NotMcap(_)), "{e}");
        assert!(e.to_string().contains("MCAP"), "{e}");
    }
    // The magic alone is an empty recording: recovered as such.
    let (report, file) = recovered(b"\x89MCAP0\r\n");
    assert_eq!(report.messages, 0);
    assert!(messages(&file).is_empty());
}

/// A small recording (messages on two channels, four flushed chunks, metadata, an
/// attachment, then finished) for the property tests, with each chunk's byte range and
/// message count.
fn small_recording() -> (Vec<u8>, Vec<(u64, u64, u64)>, u64) {
    let disk = Disk::default();
    let mut rec = Recorder::new(disk.clone())
        .unwrap()
        .with_flush_interval(Some(100));
    rec.metadata("m", BTreeMap::from([("k".into(), "v".into())]))
        .unwrap();
    rec.attach(&Attachment::toml("a.toml", "x = 1\n", 0))
        .unwrap();
    let a = rec.channel::<FluidPressure>("/a").unwrap();
    let b = rec.channel::<FluidPressure>("/b").unwrap();
    let mut n = 0;
    for i in 0..400u64 {
        rec.write(if i % 3 == 0 { b } else { a }, i, &pressure(i, i as f64))
            .unwrap();
        n += 1;
        rec.flush_if_due(i).unwrap();
    }
    rec.finish().unwrap();
    let bytes = disk.bytes();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let chunks = summary
        .chunk_indexes
        .iter()
        .map(|c| {
            let count = summary.stream_chunk(&bytes, c).unwrap().count() as u64;
            (
                c.chunk_start_offset,
                c.chunk_start_offset + c.chunk_length,
                count,
            )
        })
        .collect();
    (bytes, chunks, n)
}

/// Recovers and checks what any recovery must give: a valid indexed file whose messages are
/// originals (value = stamp as written), none twice.
fn recover_and_check(input: &[u8]) -> Option<u64> {
    recover_and_check_with(input, false)
}

/// [`recover_and_check`]; `repeats`: the input itself holds some records twice.
fn recover_and_check_with(input: &[u8], repeats: bool) -> Option<u64> {
    let mut out = Cursor::new(Vec::new());
    let report = match recover(input, &mut out) {
        Ok(r) => r,
        Err(RecoverError::NotMcap(_)) => return None,
        Err(e) => panic!("only a broken magic may be refused: {e}"),
    };
    let file = out.into_inner();
    let msgs = messages(&file);
    assert_eq!(msgs.len() as u64, report.messages);
    let mut seen = std::collections::HashSet::new();
    for (topic, seq, t, pa) in &msgs {
        assert_eq!(*pa, *t as f64, "a message as it was written");
        assert!(
            seen.insert((topic.clone(), *seq)) || repeats,
            "no message twice"
        );
    }
    Some(report.messages)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn a_truncation_keeps_every_chunk_before_it(cut in 0usize..20_000) {
        let (bytes, chunks, _) = small_recording();
        let cut = cut.min(bytes.len());
        let got = recover_and_check(&bytes[..cut]);
        let whole: u64 = chunks.iter().filter(|c| c.1 <= cut as u64).map(|c| c.2).sum();
        if cut >= 8 {
            prop_assert!(got.unwrap() >= whole, "{got:?} < {whole} at {cut}");
        }
    }

    #[test]
    fn a_flipped_byte_costs_at_most_its_chunk(at in 0usize..20_000, xor in 1u8..=255) {
        let (mut bytes, chunks, n) = small_recording();
        let at = at % bytes.len();
        bytes[at] ^= xor;
        let got = recover_and_check(&bytes);
        if at >= 8 {
            let got = got.expect("only the magic's bytes make it not an MCAP file");
            let hit = chunks.iter().position(|c| c.0 <= at as u64 && (at as u64) < c.1);
            match hit {
                // The first chunk holds the channel declarations; without it, the
                // summary's copies declare them.
                Some(i) => prop_assert!(got >= n - chunks[i].2, "{got} at {at} (chunk {i})"),
                None => prop_assert!(got == n, "{got} at {at}"),
            }
        }
    }

    #[test]
    fn any_bytes_after_the_magic_give_a_valid_file(tail in proptest::collection::vec(any::<u8>(), 0..4096)) {
        let mut bytes = b"\x89MCAP0\r\n".to_vec();
        bytes.extend_from_slice(&tail);
        prop_assert!(recover_and_check(&bytes).is_some());
    }

    #[test]
    fn spliced_pieces_of_a_recording_give_a_valid_file(cuts in proptest::collection::vec(0usize..20_000, 1..6)) {
        // Pieces of a real recording glued together (some maybe twice): misaligned records
        // everywhere.
        let (bytes, _, _) = small_recording();
        let mut glued = bytes[..8].to_vec();
        for w in cuts.windows(2) {
            let (a, b) = (w[0].min(w[1]) % bytes.len(), w[0].max(w[1]) % bytes.len());
            glued.extend_from_slice(&bytes[a.min(b)..a.max(b)]);
        }
        prop_assert!(recover_and_check_with(&glued, true).is_some());
    }
}
