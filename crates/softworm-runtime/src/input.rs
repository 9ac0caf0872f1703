//! Input files as both shells open them: regular files only, read to a cap.
//!
//! A path is opened without blocking and checked on the open file before anything is read:
//! a FIFO (`mkfifo f; wormctl model sweep --actuator f`) would otherwise wait for a writer
//! for ever, and `/dev/zero` or a terminal would be read until the cap. What is read, and
//! how it is parsed, stays with the caller.

use softworm_formats::limits::{ReadError, read_text_capped};
use std::fs::File;
use std::io::{self, Read};
use std::os::unix::fs::{FileTypeExt, OpenOptionsExt};
use std::path::Path;

/// Opens `path` for reading if it is a regular file (following symlinks); anything else
/// (a folder, a FIFO, a device, a socket) is refused with what it is, without waiting.
pub fn open_regular(path: &Path) -> io::Result<File> {
    // O_NONBLOCK: opening a FIFO with no writer returns at once instead of waiting; on a
    // regular file it changes nothing.
    let f = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(nix::libc::O_NONBLOCK)
        .open(path)?;
    let t = f.metadata()?.file_type();
    if t.is_file() {
        return Ok(f);
    }
    let what = if t.is_dir() {
        "a folder"
    } else if t.is_fifo() {
        "a FIFO (named pipe)"
    } else if t.is_char_device() {
        "a character device"
    } else if t.is_block_device() {
        "a block device"
    } else if t.is_socket() {
        "a socket"
    } else {
        "not a regular file"
    };
    Err(io::Error::new(
        io::ErrorKind::InvalidInput,
        format!("it is {what}, not a regular file"),
    ))
}

/// Reads a regular file as UTF-8 text, at most `limit` bytes.
pub fn read_text_file(path: &Path, limit: u64) -> Result<String, ReadError> {
    read_text_capped(open_regular(path)?, limit)
}

/// Reads a regular file's bytes, at most `limit` (refused past it, reading stops there).
pub fn read_file_capped(path: &Path, limit: u64) -> Result<Vec<u8>, ReadError> {
    let f = open_regular(path)?;
    let mut buf = Vec::new();
    f.take(limit.saturating_add(1)).read_to_end(&mut buf)?;
    if buf.len() as u64 > limit {
        return Err(ReadError::TooLarge { limit });
    }
    Ok(buf)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fifo_a_device_and_a_folder_are_refused_at_once_and_a_file_is_read() {
        let d = tempfile::tempdir().unwrap();
        let fifo = d.path().join("f");
        let made = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap();
        assert!(made.success());
        let e = read_text_file(&fifo, 100).unwrap_err().to_string();
        assert!(e.contains("FIFO"), "{e}");
        let e = read_file_capped(Path::new("/dev/zero"), 100)
            .unwrap_err()
            .to_string();
        assert!(e.contains("character device"), "{e}");
        let e = read_text_file(d.path(), 100).unwrap_err().to_string();
        assert!(e.contains("folder"), "{e}");
        let p = d.path().join("a.toml");
        std::fs::write(&p, "x = 1").unwrap();
        assert_eq!(read_text_file(&p, 100).unwrap(), "x = 1");
        assert!(matches!(
            read_file_capped(&p, 2),
            Err(ReadError::TooLarge { limit: 2 })
        ));
    }
}
