//! Where `bevloc run`'s records go: stdout, a file or UDP, one JSON line per set.
//!
//! An output that fails does not stop the localizer: a UDP send that fails (the peer's
//! network gone) and a file write that fails (a full disk) are counted, logged when the
//! failures start and when the output works again, and the loop goes on; the end of the run
//! logs how many records were not delivered. A file keeps whole records only: a write that
//! fails part-way is cut back to the last whole line, so the file stays JSON lines for
//! whoever reads it after the disk has room again. Stdout is different: it is the pipe to
//! whoever reads the records, and when it closes that reader is gone, so the run ends
//! (exit 1).

use std::fs::File;
use std::io::{self, Write};
use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;

use crate::inputs::BadInput;
use crate::pose_out::Record;
use crate::profile::SinkProfile;

/// A file the sink appends records to: a `File` on the car, a scripted one in the tests.
pub trait RecordFile {
    /// Appends all of `line` (a partial write may be left behind on error).
    fn append(&mut self, line: &[u8]) -> io::Result<()>;
    /// Cuts the file back to `len` bytes.
    fn truncate(&mut self, len: u64) -> io::Result<()>;
    /// Makes what was appended durable.
    fn sync(&mut self) -> io::Result<()>;
}

impl RecordFile for File {
    fn append(&mut self, line: &[u8]) -> io::Result<()> {
        self.write_all(line)
    }

    fn truncate(&mut self, len: u64) -> io::Result<()> {
        self.set_len(len)
    }

    fn sync(&mut self) -> io::Result<()> {
        self.sync_data()
    }
}

enum Target {
    Stdout(io::Stdout),
    File {
        file: Box<dyn RecordFile>,
        path: PathBuf,
        /// Length of the file's whole records (where a failed write is cut back to).
        whole_len: u64,
    },
    Udp(UdpSocket, SocketAddr),
}

/// The records' output. The line buffer is allocated once; a record is one write.
pub struct Sink {
    target: Target,
    line: Vec<u8>,
    /// Records that could not be delivered (UDP sends, file writes).
    pub failed: u64,
    /// Failures since the output last worked (0: it works).
    failing: u64,
}

impl Sink {
    pub fn open(p: &SinkProfile) -> anyhow::Result<Sink> {
        let target = match p {
            SinkProfile::Stdout => Target::Stdout(io::stdout()),
            SinkProfile::File { path } => {
                let cannot = |e: io::Error| {
                    BadInput(format!(
                        "output.sink.path: cannot open {}: {e}",
                        path.display()
                    ))
                };
                let file = std::fs::OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(path)
                    .map_err(cannot)?;
                let whole_len = file.metadata().map_err(cannot)?.len();
                Target::File {
                    file: Box::new(file),
                    path: path.clone(),
                    whole_len,
                }
            }
            SinkProfile::Udp { to } => {
                let any: SocketAddr = if to.is_ipv4() {
                    "0.0.0.0:0".parse()?
                } else {
                    "[::]:0".parse()?
                };
                let socket = UdpSocket::bind(any)
                    .map_err(|e| BadInput(format!("output.sink.to: cannot open a socket: {e}")))?;
                Target::Udp(socket, *to)
            }
        };
        Ok(Sink::with_target(target))
    }

    fn with_target(target: Target) -> Sink {
        Sink {
            target,
            line: Vec::with_capacity(8192),
            failed: 0,
            failing: 0,
        }
    }

    /// Writes one record. A UDP or file failure is counted and the loop goes on; a closed
    /// stdout is returned (the run ends).
    pub fn send(&mut self, r: &Record) -> anyhow::Result<()> {
        self.line.clear();
        serde_json::to_writer(&mut self.line, r)?;
        let delivered = match &mut self.target {
            Target::Stdout(out) => {
                self.line.push(b'\n');
                let mut lock = out.lock();
                lock.write_all(&self.line)?;
                lock.flush()?;
                Ok(())
            }
            Target::File {
                file,
                path,
                whole_len,
            } => {
                self.line.push(b'\n');
                match file.append(&self.line) {
                    Ok(()) => {
                        *whole_len += self.line.len() as u64;
                        Ok(())
                    }
                    Err(e) => {
                        // Cut off what part of the record got written; if even that fails
                        // the next write still starts a line of its own.
                        if let Err(t) = file.truncate(*whole_len) {
                            log::debug!(
                                "{}: cannot cut back to {whole_len} bytes: {t}",
                                path.display()
                            );
                        }
                        Err((e, path.display().to_string()))
                    }
                }
            }
            Target::Udp(socket, to) => socket
                .send_to(&self.line, *to)
                .map(|_| ())
                .map_err(|e| (e, to.to_string())),
        };
        match delivered {
            Ok(()) if self.failing > 0 => {
                log::info!(
                    "output works again after {} undelivered records ({} in all)",
                    self.failing,
                    self.failed
                );
                self.failing = 0;
            }
            Ok(()) => {}
            Err((e, to)) => {
                self.failed += 1;
                self.failing += 1;
                if self.failing == 1 {
                    log::warn!(
                        "output to {to}: {e}; records are counted as undelivered until it works again"
                    );
                }
            }
        }
        Ok(())
    }

    /// Makes everything written durable (file: fsync). A file whose sync fails is logged: its
    /// records were counted when their writes failed.
    pub fn flush(&mut self) -> anyhow::Result<()> {
        match &mut self.target {
            Target::Stdout(out) => out.flush()?,
            Target::File { file, path, .. } => {
                if let Err(e) = file.sync() {
                    log::warn!("{}: cannot sync: {e}", path.display());
                }
            }
            Target::Udp(..) => {}
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::RefCell;
    use std::rc::Rc;

    use crate::pose_out::fault_record;
    use crate::profile::OutputProfile;

    /// A file whose writes fail (after writing half the line, as a full disk does) while
    /// `full` is set.
    #[derive(Default, Clone)]
    struct Disk {
        bytes: Rc<RefCell<Vec<u8>>>,
        full: Rc<RefCell<bool>>,
    }

    impl RecordFile for Disk {
        fn append(&mut self, line: &[u8]) -> io::Result<()> {
            let mut b = self.bytes.borrow_mut();
            if *self.full.borrow() {
                b.extend_from_slice(&line[..line.len() / 2]);
                return Err(io::Error::from_raw_os_error(28)); // ENOSPC
            }
            b.extend_from_slice(line);
            Ok(())
        }

        fn truncate(&mut self, len: u64) -> io::Result<()> {
            self.bytes.borrow_mut().truncate(len as usize);
            Ok(())
        }

        fn sync(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    fn send(sink: &mut Sink, set: u64) {
        let out = OutputProfile::default();
        let r = fault_record(
            &out,
            set,
            set,
            crate::pose_out::Outcome::NoInitial,
            None,
            "test",
        );
        sink.send(&r).unwrap();
    }

    #[test]
    fn a_full_disk_loses_counted_records_keeps_whole_lines_and_recovers() {
        let disk = Disk::default();
        let mut sink = Sink::with_target(Target::File {
            file: Box::new(disk.clone()),
            path: "/test/records.jsonl".into(),
            whole_len: 0,
        });
        for set in 0..10 {
            *disk.full.borrow_mut() = (3..7).contains(&set);
            send(&mut sink, set);
        }
        assert_eq!(sink.failed, 4);
        assert_eq!(sink.failing, 0, "the last writes worked");
        let text = String::from_utf8(disk.bytes.borrow().clone()).unwrap();
        let sets: Vec<u64> = text
            .lines()
            .map(|l| {
                serde_json::from_str::<serde_json::Value>(l).unwrap()["bevloc"]["set"]
                    .as_u64()
                    .unwrap()
            })
            .collect();
        assert_eq!(sets, [0, 1, 2, 7, 8, 9], "{text}");
    }

    #[test]
    fn udp_sends_that_fail_are_counted_and_the_loop_goes_on() {
        // A broadcast address without SO_BROADCAST: every send fails (EACCES), as to a peer
        // whose network is gone.
        let to: SocketAddr = "255.255.255.255:9".parse().unwrap();
        let mut sink = Sink::open(&SinkProfile::Udp { to }).unwrap();
        for set in 0..3 {
            send(&mut sink, set);
        }
        assert_eq!((sink.failed, sink.failing), (3, 3));
        // The same sink to a peer that listens: delivered again, the failure streak ends.
        let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        rx.set_read_timeout(Some(std::time::Duration::from_secs(5)))
            .unwrap();
        if let Target::Udp(_, dest) = &mut sink.target {
            *dest = rx.local_addr().unwrap();
        }
        send(&mut sink, 3);
        assert_eq!((sink.failed, sink.failing), (3, 0));
        let mut buf = [0u8; 4096];
        let n = rx.recv(&mut buf).unwrap();
        let v: serde_json::Value = serde_json::from_slice(&buf[..n]).unwrap();
        assert_eq!(v["bevloc"]["set"], 3);
    }
}
