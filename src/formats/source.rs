//! Buffered byte input that knows the file offset of every byte, for exact error positions.

use std::io::{ErrorKind, Read};
use std::path::{Path, PathBuf};

use super::ReadError;

/// Default number of bytes read from the input at a time.
pub const CHUNK_BYTES: usize = 1 << 20;

/// A byte stream with look-ahead, consumed front to back, that tracks the file offset.
pub struct ByteSource {
    input: Box<dyn Read + Send>,
    path: PathBuf,
    buf: Vec<u8>,
    start: usize,
    end: usize,
    /// File offset of `buf[start]`.
    offset: u64,
    eof: bool,
}

impl ByteSource {
    /// Wraps `input`; `path` names it in errors.
    pub fn new(input: Box<dyn Read + Send>, path: PathBuf) -> Self {
        Self { input, path, buf: Vec::new(), start: 0, end: 0, offset: 0, eof: false }
    }

    /// The name used in errors.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// File offset of the next unconsumed byte.
    pub fn offset(&self) -> u64 {
        self.offset
    }

    /// The bytes buffered and not yet consumed.
    pub fn available(&self) -> &[u8] {
        &self.buf[self.start..self.end]
    }

    /// Makes at least `n` bytes available, fewer only at the end of the input, and
    /// returns everything available.
    pub fn peek(&mut self, n: usize) -> Result<&[u8], ReadError> {
        if self.end - self.start < n && !self.eof {
            self.buf.copy_within(self.start..self.end, 0);
            self.end -= self.start;
            self.start = 0;
            if self.buf.len() < n {
                self.buf.resize(n.max(CHUNK_BYTES.min(n.saturating_mul(2))), 0);
            }
            while self.end < n && !self.eof {
                match self.input.read(&mut self.buf[self.end..]) {
                    Ok(0) => self.eof = true,
                    Ok(k) => self.end += k,
                    Err(e) if e.kind() == ErrorKind::Interrupted => {}
                    Err(e) => return Err(ReadError::io(&self.path, e)),
                }
            }
        }
        Ok(self.available())
    }

    /// Makes up to `count` whole fixed-size records available and returns how many bytes
    /// they take (`None` at the end of the input); a partial record at the end is a
    /// truncation error at its offset, naming `what` a record is.
    pub fn peek_records(&mut self, record_bytes: usize, count: usize, what: &str) -> Result<Option<usize>, ReadError> {
        let offset = self.offset;
        let want = count.max(1) * record_bytes;
        let have = self.peek(want)?.len();
        if have < record_bytes {
            if have == 0 {
                return Ok(None);
            }
            let what = format!("{what}: {have} bytes of {record_bytes}");
            return Err(ReadError::truncated(&self.path, offset, what));
        }
        Ok(Some(have.min(want) / record_bytes * record_bytes))
    }

    /// Consumes `n` available bytes.
    pub fn consume(&mut self, n: usize) {
        debug_assert!(n <= self.end - self.start);
        self.start += n;
        self.offset += n as u64;
    }

    /// Whether every byte has been consumed.
    pub fn at_end(&mut self) -> Result<bool, ReadError> {
        Ok(self.peek(1)?.is_empty())
    }

    /// Consumes exactly `n` bytes into a new vector, or fails with a truncation error
    /// that says `what` was being read.
    pub fn take_vec(&mut self, n: usize, what: &str) -> Result<Vec<u8>, ReadError> {
        let at = self.offset;
        let mut out = Vec::with_capacity(n.min(CHUNK_BYTES * 64));
        while out.len() < n {
            let want = (n - out.len()).min(CHUNK_BYTES);
            let got = self.peek(want)?;
            if got.is_empty() {
                return Err(ReadError::truncated(
                    &self.path,
                    at,
                    format!("{what}: needs {n} bytes, the file has {}", out.len()),
                ));
            }
            let k = got.len().min(want);
            out.extend_from_slice(&got[..k]);
            self.consume(k);
        }
        Ok(out)
    }

    /// Consumes exactly `N` bytes as an array, or fails with a truncation error.
    pub fn take_array<const N: usize>(&mut self, what: &str) -> Result<[u8; N], ReadError> {
        let at = self.offset;
        let have = self.peek(N)?.len();
        if have < N {
            return Err(ReadError::truncated(&self.path, at, format!("{what}: needs {N} bytes, the file has {have}")));
        }
        let mut a = [0u8; N];
        a.copy_from_slice(&self.available()[..N]);
        self.consume(N);
        Ok(a)
    }

    /// Skips up to `n` bytes, fewer where the input ends first; returns how many.
    pub fn skip_up_to(&mut self, n: u64) -> Result<u64, ReadError> {
        let mut left = n;
        while left > 0 {
            let want = left.min(CHUNK_BYTES as u64) as usize;
            let got = self.peek(want)?.len().min(want);
            if got == 0 {
                break;
            }
            self.consume(got);
            left -= got as u64;
        }
        Ok(n - left)
    }

    /// Skips exactly `n` bytes, or fails with a truncation error.
    pub fn skip(&mut self, n: u64, what: &str) -> Result<(), ReadError> {
        let at = self.offset;
        let mut left = n;
        while left > 0 {
            let want = left.min(CHUNK_BYTES as u64) as usize;
            let got = self.peek(want)?.len().min(want);
            if got == 0 {
                return Err(ReadError::truncated(
                    &self.path,
                    at,
                    format!("{what}: needs {n} bytes, the file has {}", n - left),
                ));
            }
            self.consume(got);
            left -= got as u64;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A reader that returns one byte per call, to exercise partial reads.
    struct Trickle(Vec<u8>, usize);
    impl Read for Trickle {
        fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
            if self.1 >= self.0.len() || buf.is_empty() {
                return Ok(0);
            }
            buf[0] = self.0[self.1];
            self.1 += 1;
            Ok(1)
        }
    }

    #[test]
    fn peek_consume_and_offsets_survive_partial_reads() {
        let data: Vec<u8> = (0..=255u8).collect();
        let mut s = ByteSource::new(Box::new(Trickle(data, 0)), "t".into());
        assert_eq!(s.peek(10).unwrap()[..10], (0..10u8).collect::<Vec<_>>()[..]);
        s.consume(7);
        assert_eq!(s.offset(), 7);
        assert_eq!(s.take_array::<2>("x").unwrap(), [7, 8]);
        s.skip(240, "gap").unwrap();
        assert_eq!(s.take_vec(7, "tail").unwrap(), (249..=255u8).collect::<Vec<_>>());
        assert!(s.at_end().unwrap());
        let e = s.take_array::<4>("record").unwrap_err().to_string();
        assert!(e.contains("truncated at byte 256"), "{e}");
    }
}
