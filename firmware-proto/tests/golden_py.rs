//! The golden vectors against two implementations that share no code with this crate: a
//! Python re-implementation of the encodings written from README.md (`golden_check.py`), and
//! the README's own C reference code (CRC-16, COBS, CRC-8), compiled and run. Each is skipped
//! (with a message saying so) where its tool is missing.

use std::path::Path;
use std::process::Command;

const GOLDEN: &str = include_str!("golden.txt");
const README: &str = include_str!("../README.md");

fn dir() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn python_re_implementation_reproduces_every_vector() {
    let script = dir().join("tests/golden_check.py");
    let golden = dir().join("tests/golden.txt");
    let out = match Command::new("python3").arg(&script).arg(&golden).output() {
        Ok(o) => o,
        Err(e) => {
            println!("skipped: no python3 ({e})");
            return;
        }
    };
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let vectors = GOLDEN
        .lines()
        .filter(|l| !l.trim().is_empty() && !l.starts_with('#'))
        .count();
    assert!(
        stdout.contains(&format!("{vectors} vectors match")),
        "{stdout}"
    );
}

/// The ```c blocks of the README, in order.
fn c_blocks() -> Vec<&'static str> {
    README
        .split("```c\n")
        .skip(1)
        .map(|rest| rest.split("```").next().unwrap_or(""))
        .collect()
}

fn hex(s: &str) -> Vec<u8> {
    s.split_whitespace()
        .map(|b| u8::from_str_radix(b, 16).unwrap())
        .collect()
}

fn c_array(bytes: &[u8]) -> String {
    let items: Vec<String> = bytes.iter().map(|b| format!("0x{b:02X}")).collect();
    format!("{{{}}}", items.join(","))
}

#[test]
fn readme_c_reference_code_checks_every_vector() {
    let blocks = c_blocks();
    assert_eq!(blocks.len(), 3, "CRC-16, COBS, CRC-8 blocks expected");
    // For every vector: the serial frame COBS-decodes, its CRC-16 checks and it re-encodes to
    // itself; every checked CAN message's check byte is the CRC-8 of its covered bytes.
    let mut checks = String::new();
    for l in GOLDEN
        .lines()
        .filter(|l| !l.trim().is_empty() && !l.starts_with('#'))
    {
        let cols: Vec<&str> = l.split(" | ").map(str::trim).collect();
        let serial = hex(cols[2]);
        let enc = &serial[..serial.len() - 1];
        checks += &format!(
            "{{ static const uint8_t f[] = {}; if (!serial_ok(f, {})) {{ puts(\"serial {}\"); return 1; }} }}\n",
            c_array(enc),
            enc.len(),
            cols[0]
        );
        if cols[4] == "-" {
            continue;
        }
        // Covered bytes: each frame's id LE + data, the last frame's check excluded (one
        // CRC-8 byte; two CRC-16 bytes for a sample, whose last frame is part C).
        let frames: Vec<&str> = cols[4].split_whitespace().collect();
        let sample = frames.len() == 3;
        let check_len = if sample { 2 } else { 1 };
        let mut covered = Vec::new();
        let mut check = Vec::new();
        for (i, f) in frames.iter().enumerate() {
            let (id, data) = f.split_once('#').unwrap();
            let id = u16::from_str_radix(id, 16).unwrap();
            let data: Vec<u8> = (0..data.len())
                .step_by(2)
                .map(|k| u8::from_str_radix(&data[k..k + 2], 16).unwrap())
                .collect();
            covered.extend_from_slice(&id.to_le_bytes());
            if i + 1 == frames.len() {
                covered.extend_from_slice(&data[..data.len() - check_len]);
                check = data[data.len() - check_len..].to_vec();
            } else {
                covered.extend_from_slice(&data);
            }
        }
        let call = if sample {
            let value = u16::from_le_bytes([check[0], check[1]]);
            format!("crc16_ccitt_false(c, {}) != 0x{value:04X}", covered.len())
        } else {
            format!("crc8_autosar(c, {}) != 0x{:02X}", covered.len(), check[0])
        };
        checks += &format!(
            "{{ static const uint8_t c[] = {}; if ({call}) {{ puts(\"check {}\"); return 1; }} }}\n",
            c_array(&covered),
            cols[0]
        );
    }
    let program = format!(
        "#include <stdint.h>\n#include <stddef.h>\n#include <stdio.h>\n#include <string.h>\n\
         {}\n{}\n{}\n\
         static int serial_ok(const uint8_t *enc, size_t n) {{\n\
           uint8_t raw[64], again[80]; int k = cobs_decode(enc, n, raw);\n\
           if (k < 5) return 0;\n\
           uint16_t crc = crc16_ccitt_false(raw, (size_t)k - 2);\n\
           if (raw[k - 2] != (crc & 0xFF) || raw[k - 1] != (crc >> 8)) return 0;\n\
           size_t m = cobs_encode(raw, (size_t)k, again);\n\
           return m == n && memcmp(again, enc, n) == 0;\n\
         }}\n\
         int main(void) {{\n\
           if (crc16_ccitt_false((const uint8_t *)\"123456789\", 9) != 0x29B1) return 2;\n\
           if (crc8_autosar((const uint8_t *)\"123456789\", 9) != 0xDF) return 3;\n\
           {checks}\n\
           puts(\"all vectors ok\");\n\
           return 0;\n\
         }}\n",
        blocks[0], blocks[1], blocks[2]
    );
    let tmp = std::env::temp_dir().join(format!("softworm-readme-c-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    let src = tmp.join("readme.c");
    let exe = tmp.join("readme");
    std::fs::write(&src, program).unwrap();
    let cc = match Command::new("cc")
        .args(["-std=c99", "-Wall", "-Werror", "-O1", "-o"])
        .arg(&exe)
        .arg(&src)
        .output()
    {
        Ok(o) => o,
        Err(e) => {
            println!("skipped: no C compiler ({e})");
            return;
        }
    };
    assert!(
        cc.status.success(),
        "the README's C does not compile:\n{}",
        String::from_utf8_lossy(&cc.stderr)
    );
    let run = Command::new(&exe).output().unwrap();
    let _ = std::fs::remove_dir_all(&tmp);
    assert!(
        run.status.success(),
        "exit {:?}: {}",
        run.status.code(),
        String::from_utf8_lossy(&run.stdout)
    );
    assert!(String::from_utf8_lossy(&run.stdout).contains("all vectors ok"));
}
