//! fdeflate's DEFLATE stream of PNG rows, coded again only where rows changed.
//!
//! fdeflate (the coder at [`crate::encode::SETTING`]) codes every byte with one
//! fixed Huffman table and codes each `write_data` call, one filtered row as the
//! png crate drives it, on its own: a row's bits follow from its bytes alone,
//! and from any 8-byte chunk on they follow from the bytes from there and the
//! run of zeros not yet coded. An image that differs from a base in a span of
//! some rows has the base's bits everywhere else. [`CodedRows`] keeps a base's
//! rows coded, with checkpoints every [`MARK`] bytes of a row; its
//! [`Stream`] copies those bits and codes again only from the checkpoint before
//! a changed span to the first checkpoint after it where its run agrees with
//! the base's. Adler-32 is combined from the sums of the same pieces. The
//! stream is fdeflate's, bit for bit (tested against it below).
//!
//! The code table, the zlib header and the chunk loop follow fdeflate 0.3.7's
//! `compress.rs` and `tables.rs` (MIT OR Apache-2.0).

use std::ops::Range;

/// Bytes of a row between checkpoints (a multiple of fdeflate's 8-byte chunk).
pub const MARK: usize = 64;

/// Adler-32's modulus.
const MOD: u64 = 65521;

/// fdeflate's code length for each literal/length symbol.
const LENGTHS: [u8; 286] = [
    2, 3, 4, 5, 5, 6, 6, 7, 7, 7, 8, 8, 8, 8, 8, 9, 9, 9, 9, 9, 9, 9, 10, 10, 10, 10, 10, 10, 10,
    10, 10, 11, 11, 11, 11, 11, 11, 11, 11, 11, 11, 11, 11, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12,
    12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12,
    12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12,
    12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12,
    12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12,
    12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12,
    12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12,
    12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 11, 11, 11, 11, 11, 11, 11,
    11, 11, 11, 10, 11, 10, 10, 10, 10, 10, 10, 10, 10, 10, 9, 9, 9, 9, 9, 8, 9, 8, 8, 8, 8, 8, 7,
    7, 7, 6, 6, 6, 5, 4, 3, 12, 12, 12, 9, 9, 11, 10, 11, 11, 10, 11, 11, 11, 11, 11, 11, 12, 11,
    12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 9,
];

/// The canonical codes of [`LENGTHS`], bit-reversed as DEFLATE writes them.
const CODES: [u16; 286] = canonical_codes(&LENGTHS);

const fn canonical_codes(lengths: &[u8; 286]) -> [u16; 286] {
    let mut codes = [0u16; 286];
    let mut code = 0u32;
    let mut len = 1;
    while len <= 16 {
        let mut i = 0;
        while i < lengths.len() {
            if lengths[i] == len {
                codes[i] = (code as u16).reverse_bits() >> (16 - len);
                code += 1;
            }
            i += 1;
        }
        code <<= 1;
        len += 1;
    }
    assert!(code == 2 << 16, "a complete prefix code");
    codes
}

/// The first length code (257) and the lengths each one starts at (DEFLATE,
/// RFC 1951 section 3.2.5).
const LENGTH_BASE: [u32; 29] = [
    3, 4, 5, 6, 7, 8, 9, 10, 11, 13, 15, 17, 19, 23, 27, 31, 35, 43, 51, 59, 67, 83, 99, 115, 131,
    163, 195, 227, 258,
];
const LENGTH_EXTRA: [u32; 29] = [
    0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2, 3, 3, 3, 3, 4, 4, 4, 4, 5, 5, 5, 5, 0,
];

/// fdeflate's zlib header and the start of its one block, the code lengths of
/// [`LENGTHS`]; the last byte holds 5 bits.
const HEADER: [u8; 54] = [
    120, 1, 237, 192, 3, 160, 36, 89, 150, 198, 241, 255, 119, 238, 141, 200, 204, 167, 114, 75,
    99, 174, 109, 219, 182, 109, 219, 182, 109, 219, 182, 109, 105, 140, 158, 150, 74, 175, 158,
    50, 51, 34, 238, 249, 118, 183, 106, 122, 166, 135, 59, 107, 213, 15,
];

/// Bits written least significant first, as DEFLATE packs them.
#[derive(Default)]
struct Bits {
    out: Vec<u8>,
    buffer: u64,
    /// Bits in `buffer`, always under 64.
    nbits: u32,
}

impl Bits {
    /// Appends the low `n` bits of `bits` (`n <= 64`, no higher bit set).
    #[inline]
    fn put(&mut self, bits: u64, n: u32) {
        self.buffer |= bits << self.nbits;
        self.nbits += n;
        if self.nbits >= 64 {
            self.out.extend_from_slice(&self.buffer.to_le_bytes());
            self.nbits -= 64;
            self.buffer = bits.checked_shr(n - self.nbits).unwrap_or(0);
        }
    }

    fn len(&self) -> u64 {
        self.out.len() as u64 * 8 + u64::from(self.nbits)
    }

    /// Appends bits `range` of `src`, the bytes of finished [`Bits`] followed
    /// by 8 zero bytes.
    fn copy(&mut self, src: &[u8], range: Range<u64>) {
        let mut at = range.start;
        while at < range.end {
            let n = (range.end - at).min(56) as u32;
            let i = (at / 8) as usize;
            let word = u64::from_le_bytes(src[i..i + 8].try_into().expect("8 bytes")) >> (at % 8);
            self.put(word & ((1u64 << n) - 1), n);
            at += u64::from(n);
        }
    }

    /// The bytes, the last padded with zero bits.
    fn finish(mut self) -> Vec<u8> {
        let tail = self.nbits.div_ceil(8) as usize;
        self.out
            .extend_from_slice(&self.buffer.to_le_bytes()[..tail]);
        self.out
    }
}

fn literals(bits: &mut Bits, bytes: &[u8]) {
    for &b in bytes {
        bits.put(u64::from(CODES[b as usize]), u32::from(LENGTHS[b as usize]));
    }
}

/// A run of `run` zeros: one literal, then matches at distance 1 (whose
/// distance code is the single bit 0), as fdeflate codes it.
fn code_run(bits: &mut Bits, mut run: u32) {
    bits.put(u64::from(CODES[0]), u32::from(LENGTHS[0]));
    run -= 1;
    while run >= 258 {
        bits.put(u64::from(CODES[285]), u32::from(LENGTHS[285]) + 1);
        run -= 258;
    }
    if run > 4 {
        let sym = LENGTH_BASE.partition_point(|&base| base <= run) - 1;
        let extra = LENGTH_EXTRA[sym];
        bits.put(u64::from(CODES[257 + sym]), u32::from(LENGTHS[257 + sym]));
        bits.put(u64::from((run - 3) & ((1 << extra) - 1)), extra + 1);
    } else {
        // Literal zeros: their code is all zero bits.
        bits.put(0, run * u32::from(LENGTHS[0]));
    }
}

/// fdeflate's loop over whole 8-byte chunks; `run` carries the zeros not yet coded.
fn code_chunks(bits: &mut Bits, data: &[u8], run: &mut u32) {
    debug_assert!(data.len().is_multiple_of(8));
    for chunk in data.chunks_exact(8) {
        let word = u64::from_le_bytes(chunk.try_into().expect("8 bytes"));
        if word == 0 {
            *run += 8;
            continue;
        }
        if *run > 0 {
            let leading = word.trailing_zeros() / 8;
            code_run(bits, *run + leading);
            *run = 0;
            if leading > 0 {
                *run = word.leading_zeros() / 8;
                literals(bits, &chunk[leading as usize..8 - *run as usize]);
                continue;
            }
        }
        let trailing = word.leading_zeros() / 8;
        if trailing > 0 {
            literals(bits, &chunk[..8 - trailing as usize]);
            *run = trailing;
            continue;
        }
        // Four codes of at most 12 bits at a time.
        for half in chunk.chunks_exact(4) {
            let (mut packed, mut n) = (0u64, 0u32);
            for &b in half {
                packed |= u64::from(CODES[b as usize]) << n;
                n += u32::from(LENGTHS[b as usize]);
            }
            bits.put(packed, n);
        }
    }
}

/// The end of a row: the zeros pending, then the bytes after the last whole chunk.
fn code_tail(bits: &mut Bits, run: u32, remainder: &[u8]) {
    if run > 0 {
        code_run(bits, run);
    }
    literals(bits, remainder);
}

/// Adler-32's two sums over `len` bytes without its initial 1: the bytes'
/// sum, and the sum of each byte times the number of bytes from it to the end.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Sums {
    s1: u64,
    s2: u64,
    len: u64,
}

impl Sums {
    fn of(bytes: &[u8]) -> Sums {
        let mut adler = simd_adler32::Adler32::new();
        adler.write(bytes);
        let sum = u64::from(adler.finish());
        let len = bytes.len() as u64;
        Sums {
            s1: ((sum & 0xffff) + MOD - 1) % MOD,
            s2: ((sum >> 16) + MOD - len % MOD) % MOD,
            len,
        }
    }

    /// These bytes followed by `next`'s.
    fn then(self, next: Sums) -> Sums {
        Sums {
            s1: (self.s1 + next.s1) % MOD,
            s2: (self.s2 + next.len % MOD * self.s1 + next.s2) % MOD,
            len: self.len + next.len,
        }
    }

    /// The bytes from `self`'s end to `whole`'s, of which `self` is a prefix.
    fn after(self, whole: Sums) -> Sums {
        let len = whole.len - self.len;
        Sums {
            s1: (whole.s1 + MOD - self.s1) % MOD,
            s2: (whole.s2 + 2 * MOD * MOD - self.s2 - len % MOD * self.s1) % MOD,
            len,
        }
    }

    fn adler32(self) -> u32 {
        let a = (1 + self.s1) % MOD;
        let b = (self.len % MOD + self.s2) % MOD;
        (b << 16 | a) as u32
    }
}

/// The coder's state before a row's byte at a checkpoint: the bits so far,
/// the zeros pending, and the Adler sums of the row up to it.
#[derive(Clone, Copy)]
struct Mark {
    bit: u64,
    run: u32,
    sums: Sums,
}

/// A base image's filtered rows and their fdeflate codes, with checkpoints.
pub struct CodedRows {
    rows: Vec<u8>,
    row_len: usize,
    /// Where the last whole 8-byte chunk of a row ends.
    full: usize,
    /// Every row's code, one after another, then 8 zero bytes.
    bits: Vec<u8>,
    /// Per row: a checkpoint every [`MARK`] bytes below `full`, at `full`,
    /// and at the row's end.
    marks: Vec<Mark>,
}

impl CodedRows {
    /// Codes `rows`, filtered rows of `row_len` bytes each (filter byte included).
    pub fn new(rows: Vec<u8>, row_len: usize) -> CodedRows {
        assert!(row_len > 0 && rows.len().is_multiple_of(row_len));
        let full = row_len / 8 * 8;
        let mut bits = Bits::default();
        let mut marks = Vec::with_capacity(rows.len() / row_len * (full.div_ceil(MARK) + 2));
        for row in rows.chunks_exact(row_len) {
            let (mut run, mut sums) = (0, Sums::default());
            for start in (0..full).step_by(MARK) {
                marks.push(Mark {
                    bit: bits.len(),
                    run,
                    sums,
                });
                let piece = &row[start..(start + MARK).min(full)];
                code_chunks(&mut bits, piece, &mut run);
                sums = sums.then(Sums::of(piece));
            }
            marks.push(Mark {
                bit: bits.len(),
                run,
                sums,
            });
            code_tail(&mut bits, run, &row[full..]);
            sums = sums.then(Sums::of(&row[full..]));
            marks.push(Mark {
                bit: bits.len(),
                run: 0,
                sums,
            });
        }
        let mut bits = bits.finish();
        bits.extend_from_slice(&[0; 8]);
        CodedRows {
            rows,
            row_len,
            full,
            bits,
            marks,
        }
    }

    /// The filtered rows.
    pub fn rows(&self) -> &[u8] {
        &self.rows
    }

    /// The bytes of a row to code again when bytes `changed` of it differ from
    /// the base's: from the checkpoint at or before them to the one at or after.
    pub fn window(&self, changed: Range<usize>) -> Range<usize> {
        let start = if changed.start >= self.full {
            self.full
        } else {
            changed.start / MARK * MARK
        };
        let end = if changed.end > self.full {
            self.row_len
        } else {
            changed.end.next_multiple_of(MARK).min(self.full)
        };
        start..end
    }

    /// A stream of this base's rows, each as it is or changed in a window.
    pub fn stream(&self) -> Stream<'_> {
        let mut bits = Bits::default();
        bits.out.extend_from_slice(&HEADER[..53]);
        bits.put(u64::from(HEADER[53]), 5);
        Stream {
            base: self,
            bits,
            sums: Sums::default(),
            copying: 0..0,
        }
    }

    fn marks_per_row(&self) -> usize {
        self.full.div_ceil(MARK) + 2
    }

    /// Row `y`'s checkpoint at byte `at` of the row (`MARK`s below `full`,
    /// `full`, or the row's end).
    fn mark(&self, y: usize, at: usize) -> Mark {
        let k = if at == self.row_len {
            self.marks_per_row() - 1
        } else if at == self.full {
            self.marks_per_row() - 2
        } else {
            debug_assert!(at.is_multiple_of(MARK) && at < self.full);
            at / MARK
        };
        self.marks[y * self.marks_per_row() + k]
    }
}

/// A zlib stream of rows of a [`CodedRows`] base: fdeflate's, were it given
/// the same rows one `write_data` call each.
pub struct Stream<'a> {
    base: &'a CodedRows,
    bits: Bits,
    sums: Sums,
    /// Base bits still to copy: consecutive copies are taken in one.
    copying: Range<u64>,
}

impl Stream<'_> {
    fn copy(&mut self, bits: Range<u64>) {
        if bits.start == self.copying.end {
            self.copying.end = bits.end;
        } else {
            self.flush();
            self.copying = bits;
        }
    }

    fn flush(&mut self) {
        let copying = std::mem::replace(&mut self.copying, 0..0);
        self.bits.copy(&self.base.bits, copying);
    }

    /// Row `y` of the base as it is.
    pub fn row(&mut self, y: usize) {
        let (start, end) = (self.base.mark(y, 0), self.base.mark(y, self.base.row_len));
        self.copy(start.bit..end.bit);
        self.sums = self.sums.then(end.sums);
    }

    /// Row `y` of the base with `window` in place of its bytes
    /// `base.window(changed)`, whose start is `at`.
    pub fn row_over(&mut self, y: usize, at: usize, window: &[u8]) {
        let base = self.base;
        let (full, row_len) = (base.full, base.row_len);
        let end = at + window.len();
        let (first, last) = (base.mark(y, 0), base.mark(y, row_len));
        let before = base.mark(y, at);
        self.copy(first.bit..before.bit);
        self.flush();
        self.sums = self.sums.then(before.sums).then(Sums::of(window));
        let mut run = before.run;
        code_chunks(&mut self.bits, &window[..end.min(full) - at], &mut run);
        if end == row_len {
            code_tail(&mut self.bits, run, &window[full - at..]);
            return;
        }
        let mut at = end;
        let after = base.mark(y, at);
        self.sums = self.sums.then(after.sums.after(last.sums));
        let row = &base.rows[y * row_len..(y + 1) * row_len];
        // The same bytes from here on: the base's bits as soon as the runs agree.
        loop {
            let mark = base.mark(y, at);
            if mark.run == run {
                self.copy(mark.bit..last.bit);
                return;
            }
            if at == full {
                code_tail(&mut self.bits, run, &row[full..]);
                return;
            }
            let next = (at + MARK).min(full);
            code_chunks(&mut self.bits, &row[at..next], &mut run);
            at = next;
        }
    }

    /// The zlib stream: the end-of-block code, the last byte padded, Adler-32.
    pub fn finish(mut self) -> Vec<u8> {
        self.flush();
        self.bits
            .put(u64::from(CODES[256]), u32::from(LENGTHS[256]));
        let mut out = self.bits.finish();
        out.extend_from_slice(&self.sums.adler32().to_be_bytes());
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// fdeflate's stream of `rows`, one `write_data` call each.
    fn fdeflate(rows: &[u8], row_len: usize) -> Vec<u8> {
        let mut compressor = fdeflate::Compressor::new(Vec::new()).expect("into memory");
        for row in rows.chunks_exact(row_len) {
            compressor.write_data(row).expect("into memory");
        }
        compressor.finish().expect("into memory")
    }

    /// Rows with what fdeflate treats apart: zero runs ending at, inside and
    /// across chunks, runs over 258, every byte value, a remainder.
    fn rows(row_len: usize, height: usize, seed: u64) -> Vec<u8> {
        let mut state = seed;
        let mut next = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 33) as usize
        };
        let mut out = vec![0u8; row_len * height];
        let mut i = 0;
        while i < out.len() {
            let len = match next() % 4 {
                0 => next() % 600,
                1 => next() % 9,
                _ => 0,
            };
            i += len;
            let bytes = next() % 12;
            for _ in 0..bytes {
                if i < out.len() {
                    out[i] = (next() % 256) as u8;
                    i += 1;
                }
            }
        }
        out
    }

    #[test]
    fn every_row_copied_is_fdeflate() {
        for row_len in [1, 7, 8, 9, 64, 65, 129, 1281, 1921] {
            let data = rows(row_len, 7, row_len as u64);
            let base = CodedRows::new(data.clone(), row_len);
            let mut stream = base.stream();
            for y in 0..7 {
                stream.row(y);
            }
            assert_eq!(
                stream.finish(),
                fdeflate(&data, row_len),
                "rows of {row_len}"
            );
        }
    }

    /// Rows changed in spans anywhere (the first byte, the remainder, a whole
    /// row, to zeros and from them) code to fdeflate's stream of the new rows.
    #[test]
    fn rows_changed_in_spans_are_fdeflate() {
        for row_len in [9, 65, 200, 1281, 1921] {
            for seed in 0..12u64 {
                let height = 9;
                let data = rows(row_len, height, seed);
                let base = CodedRows::new(data.clone(), row_len);
                let mut changed = data.clone();
                let mut spans = Vec::new();
                let mut state = seed * 7919 + row_len as u64;
                for y in 0..height {
                    state = state.wrapping_mul(6364136223846793005).wrapping_add(1);
                    let r = (state >> 33) as usize;
                    let span = match r % 5 {
                        0 => None,
                        1 => Some(0..row_len),
                        2 => Some(row_len - 1..row_len),
                        _ => {
                            let a = r / 5 % row_len;
                            Some(a..(a + 1 + r / 97 % 300).min(row_len))
                        }
                    };
                    if let Some(span) = &span {
                        for (k, b) in changed[y * row_len..][span.clone()].iter_mut().enumerate() {
                            *b = match (r + k) % 3 {
                                0 => 0,
                                1 => b.wrapping_add(1),
                                _ => (r >> (k % 16)) as u8,
                            };
                        }
                    }
                    spans.push(span);
                }
                let mut stream = base.stream();
                for (y, span) in spans.iter().enumerate() {
                    match span {
                        None => stream.row(y),
                        Some(span) => {
                            let window = base.window(span.clone());
                            assert!(window.start <= span.start && span.end <= window.end);
                            stream.row_over(
                                y,
                                window.start,
                                &changed[y * row_len..][window.clone()],
                            );
                        }
                    }
                }
                assert_eq!(
                    stream.finish(),
                    fdeflate(&changed, row_len),
                    "rows of {row_len}, seed {seed}"
                );
            }
        }
    }

    #[test]
    fn sums_combine_as_adler32_of_the_whole() {
        let data = rows(1000, 3, 5);
        let whole = Sums::of(&data);
        let (a, b) = data.split_at(1234);
        assert_eq!(Sums::of(a).then(Sums::of(b)), whole);
        assert_eq!(Sums::of(a).after(whole), Sums::of(b));
        assert_eq!(whole.adler32(), {
            let mut adler = simd_adler32::Adler32::new();
            adler.write(&data);
            adler.finish()
        });
    }
}
