//! A JPEG decoder that reproduces libjpeg-turbo's default decompression byte for byte, so that
//! decoded views equal Pillow's `Image.open(p).convert("RGB")` (which is libjpeg-turbo) and
//! image features can match PyTorch pipelines exactly.
//!
//! The lossless parts (markers, Huffman decoding, restart intervals, progressive refinement)
//! follow ITU-T T.81; the three lossy steps follow libjpeg-turbo's defaults:
//! - the "islow" integer IDCT (Loeffler-Ligtenberg-Moschytz with 13-bit constants, 2 extra
//!   bits between the passes, `x >> n` rounding by adding `1 << (n - 1)` first); results
//!   outside 0..=255 are clamped, as libjpeg-turbo's x86 SIMD IDCT does (its C code wraps
//!   values beyond -384..511, which only corrupt data reaches);
//! - "fancy" (triangle-filter) upsampling for 2x1, 1x2 and 2x2 chroma with libjpeg's
//!   alternating rounding biases, box replication for other integral ratios and for 2x
//!   components at most 2 samples wide; edge samples are replicated;
//! - YCbCr -> RGB through libjpeg's 16-bit fixed-point tables.
//!
//! The colour space is libjpeg's guess: JFIF means YCbCr, an Adobe marker's transform flag
//! decides otherwise, then component ids `R`,`G`,`B` mean RGB. Grayscale files give
//! R = G = B. Anything else (arithmetic coding, lossless or hierarchical modes, 12-bit
//! samples, CMYK/YCCK, fractional sampling ratios, DNL heights) is a [`JpegError::Unsupported`]
//! error rather than pixels that might differ, and entropy-coded data that ends early (which
//! libjpeg fills with zeros, with a warning) is a [`JpegError::Truncated`] error.

/// Why a JPEG file could not be decoded.
#[derive(Debug, thiserror::Error)]
pub enum JpegError {
    #[error("not a JPEG file (no SOI marker)")]
    NotJpeg,
    #[error("truncated JPEG file: {0}")]
    Truncated(&'static str),
    #[error("corrupt JPEG data: {0}")]
    Corrupt(String),
    #[error("unsupported JPEG: {0} (only baseline/extended/progressive Huffman 8-bit gray, YCbCr or RGB)")]
    Unsupported(String),
}

type Result<T> = std::result::Result<T, JpegError>;

/// Decoded pixels: `height` rows of `width` RGB triples.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RgbPixels {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

/// Zigzag position -> natural (row-major) index, with 16 extra entries mapping to 63 so that
/// a corrupt run past the block end lands where libjpeg's table puts it.
const NATURAL: [usize; 80] = {
    let mut t = [63usize; 80];
    let (mut i, mut r, mut c) = (0, 0i32, 0i32);
    // Walk the anti-diagonals, alternating direction.
    while i < 64 {
        t[i] = (r * 8 + c) as usize;
        i += 1;
        if (r + c) % 2 == 0 {
            if c == 7 {
                r += 1;
            } else if r == 0 {
                c += 1;
            } else {
                r -= 1;
                c += 1;
            }
        } else if r == 7 {
            c += 1;
        } else if c == 0 {
            r += 1;
        } else {
            r += 1;
            c -= 1;
        }
    }
    t
};

/// Decodes a JPEG file to RGB as libjpeg-turbo does by default (see the module doc).
pub fn decode_rgb(data: &[u8]) -> Result<RgbPixels> {
    if data.len() < 2 || data[0] != 0xFF || data[1] != 0xD8 {
        return Err(JpegError::NotJpeg);
    }
    let mut d = Decoder::default();
    let mut pos = 2;
    loop {
        let marker = next_marker(data, &mut pos)?;
        match marker {
            0xD9 => break,
            0xD0..=0xD7 | 0x01 => continue,
            _ => {}
        }
        let len = read_u16(data, pos)? as usize;
        if len < 2 || pos + len > data.len() {
            return Err(JpegError::Truncated("marker segment runs past the end"));
        }
        let seg = &data[pos + 2..pos + len];
        pos += len;
        match marker {
            0xC0..=0xC2 => d.frame(seg, marker == 0xC2)?,
            0xC3 | 0xC5..=0xC7 | 0xC9..=0xCB | 0xCD..=0xCF => {
                return Err(JpegError::Unsupported(format!(
                    "SOF{} ({})",
                    marker - 0xC0,
                    if marker >= 0xC9 {
                        "arithmetic coding"
                    } else {
                        "lossless or hierarchical"
                    }
                )))
            }
            0xC4 => d.huffman_tables(seg)?,
            0xCC => return Err(JpegError::Unsupported("arithmetic coding (DAC)".into())),
            0xDB => d.quant_tables(seg)?,
            0xDD => {
                d.restart_interval = read_u16(seg, 0)? as usize;
            }
            0xDA => pos = d.scan(seg, data, pos)?,
            0xDC => {
                return Err(JpegError::Unsupported(
                    "height given by a DNL marker".into(),
                ))
            }
            0xE0 => d.saw_jfif |= seg.len() >= 5 && &seg[..5] == b"JFIF\0",
            0xEE if seg.len() >= 12 && &seg[..5] == b"Adobe" => d.adobe_transform = Some(seg[11]),
            _ => {} // other APPn, COM, ...
        }
    }
    d.finish()
}

fn read_u16(data: &[u8], pos: usize) -> Result<u16> {
    match data.get(pos..pos + 2) {
        Some(b) => Ok(u16::from_be_bytes([b[0], b[1]])),
        None => Err(JpegError::Truncated("marker segment cut short")),
    }
}

/// Skips to the next marker (fill bytes and stray data included) and returns its code, with
/// `pos` just past it.
fn next_marker(data: &[u8], pos: &mut usize) -> Result<u8> {
    loop {
        while *pos < data.len() && data[*pos] != 0xFF {
            *pos += 1;
        }
        while *pos < data.len() && data[*pos] == 0xFF {
            *pos += 1;
        }
        match data.get(*pos) {
            None => return Err(JpegError::Truncated("no EOI marker")),
            Some(0) => *pos += 1, // a stuffed 0xFF00 in stray data
            Some(&m) => {
                *pos += 1;
                return Ok(m);
            }
        }
    }
}

/// A canonical Huffman code: a 9-bit lookup table for short codes, the T.81 `maxcode` walk for
/// longer ones.
#[derive(Clone)]
struct Huffman {
    /// `(length << 8) | symbol` for every 9-bit prefix that starts with a code of <= 9 bits.
    lookup: Vec<u16>,
    /// Largest code of each length (index = length), -1 where there is none.
    max_code: [i32; 17],
    /// `symbol index - code` for the first code of each length.
    offset: [i32; 17],
    symbols: Vec<u8>,
}

const LOOKUP_BITS: u32 = 9;

impl Huffman {
    fn new(counts: &[u8], symbols: Vec<u8>) -> Result<Huffman> {
        let mut h = Huffman {
            lookup: vec![0; 1 << LOOKUP_BITS],
            max_code: [-1; 17],
            offset: [0; 17],
            symbols,
        };
        let (mut code, mut k) = (0i32, 0usize);
        let longest = counts
            .iter()
            .rposition(|&n| n > 0)
            .map_or(0, |i| i as u32 + 1);
        for len in 1..=longest {
            let n = counts[len as usize - 1] as usize;
            h.offset[len as usize] = k as i32 - code;
            for _ in 0..n {
                // libjpeg rejects tables whose codes do not fit their lengths or are all ones.
                if code + 1 >= (1 << len) {
                    return Err(JpegError::Corrupt("bad Huffman table".into()));
                }
                if len <= LOOKUP_BITS {
                    let shift = LOOKUP_BITS - len;
                    let first = (code as usize) << shift;
                    let entry = ((len as u16) << 8) | h.symbols[k] as u16;
                    h.lookup[first..first + (1 << shift)].fill(entry);
                }
                code += 1;
                k += 1;
            }
            if n > 0 {
                h.max_code[len as usize] = code - 1;
            }
            code <<= 1;
        }
        Ok(h)
    }

    fn decode(&self, bits: &mut BitReader) -> Result<u8> {
        bits.fill();
        let entry = self.lookup[bits.peek(LOOKUP_BITS) as usize];
        if entry != 0 {
            bits.consume((entry >> 8) as u32);
            return Ok(entry as u8);
        }
        for len in LOOKUP_BITS + 1..=16 {
            let code = bits.peek(len) as i32;
            if code <= self.max_code[len as usize] {
                bits.consume(len);
                return Ok(self.symbols[(code + self.offset[len as usize]) as usize]);
            }
        }
        Err(JpegError::Corrupt("invalid Huffman code".into()))
    }
}

/// MSB-first reader of entropy-coded bytes (0xFF00 unstuffed) that stops at the next marker
/// and remembers whether a decode step read past it.
struct BitReader<'a> {
    data: &'a [u8],
    pos: usize,
    acc: u64,
    bits: u32,
    /// Zero bits appended after the data ended (marker or end of file).
    padding: u32,
    at_marker: bool,
    overrun: bool,
}

impl<'a> BitReader<'a> {
    fn new(data: &'a [u8], pos: usize) -> Self {
        BitReader {
            data,
            pos,
            acc: 0,
            bits: 0,
            padding: 0,
            at_marker: false,
            overrun: false,
        }
    }

    /// Tops the accumulator up to at least 57 bits.
    #[inline]
    fn fill(&mut self) {
        while self.bits <= 56 {
            let mut byte = 0u8;
            if self.at_marker {
                self.padding += 8;
            } else {
                match self.data.get(self.pos) {
                    Some(0xFF) if self.data.get(self.pos + 1) == Some(&0) => {
                        byte = 0xFF;
                        self.pos += 2;
                    }
                    Some(0xFF) | None => {
                        self.at_marker = true;
                        self.padding += 8;
                    }
                    Some(&b) => {
                        byte = b;
                        self.pos += 1;
                    }
                }
            }
            self.acc |= (byte as u64) << (56 - self.bits);
            self.bits += 8;
        }
    }

    /// The next `n` (1..=16) bits; the caller has filled.
    #[inline]
    fn peek(&self, n: u32) -> u32 {
        (self.acc >> (64 - n)) as u32
    }

    #[inline]
    fn consume(&mut self, n: u32) {
        self.acc <<= n;
        self.bits -= n;
        if self.bits < self.padding {
            self.overrun = true;
        }
    }

    #[inline]
    fn bits(&mut self, n: u32) -> i32 {
        if n == 0 {
            return 0;
        }
        self.fill();
        let v = self.peek(n) as i32;
        self.consume(n);
        v
    }

    #[inline]
    fn bit(&mut self) -> bool {
        self.bits(1) != 0
    }

    /// T.81's RECEIVE + EXTEND: `n` bits as a signed magnitude-category value.
    #[inline]
    fn signed(&mut self, n: u32) -> i32 {
        let v = self.bits(n);
        if n > 0 && v < (1 << (n - 1)) {
            v - (1 << n) + 1
        } else {
            v
        }
    }

    /// Drops buffered bits and expects marker RST`n` next (after any fill bytes).
    fn restart(&mut self, n: usize) -> Result<()> {
        self.acc = 0;
        self.bits = 0;
        self.padding = 0;
        self.at_marker = false;
        let mut pos = self.pos;
        let m = next_marker(self.data, &mut pos)?;
        if m != 0xD0 + (n % 8) as u8 {
            return Err(JpegError::Corrupt(format!(
                "expected restart marker RST{}, found 0xFF{m:02X}",
                n % 8
            )));
        }
        self.pos = pos;
        Ok(())
    }
}

#[derive(Default)]
struct Component {
    id: u8,
    h: usize,
    v: usize,
    quant_index: usize,
    /// The quantisation table, latched when the first scan of the component starts (as
    /// libjpeg does), natural order.
    quant: Option<[u16; 64]>,
    /// Samples of this component in the image: `ceil(image size * factor / max factor)`.
    width: usize,
    height: usize,
    /// Blocks in the MCU-padded grid.
    blocks_w: usize,
    blocks_h: usize,
    /// `blocks_w * blocks_h` blocks of 64 coefficients, natural order.
    coefs: Vec<i16>,
}

#[derive(Default)]
struct Decoder {
    width: usize,
    height: usize,
    progressive: bool,
    comps: Vec<Component>,
    h_max: usize,
    v_max: usize,
    mcus_x: usize,
    mcus_y: usize,
    quant: [Option<[u16; 64]>; 4],
    dc_tables: [Option<Huffman>; 4],
    ac_tables: [Option<Huffman>; 4],
    restart_interval: usize,
    saw_jfif: bool,
    adobe_transform: Option<u8>,
    scans: usize,
}

/// One component of a scan: its index in the frame and its tables.
struct ScanComponent {
    comp: usize,
    dc: usize,
    ac: usize,
}

impl Decoder {
    fn frame(&mut self, seg: &[u8], progressive: bool) -> Result<()> {
        if !self.comps.is_empty() {
            return Err(JpegError::Corrupt("two frame headers".into()));
        }
        if seg.len() < 6 {
            return Err(JpegError::Truncated("frame header"));
        }
        if seg[0] != 8 {
            return Err(JpegError::Unsupported(format!("{}-bit samples", seg[0])));
        }
        self.height = u16::from_be_bytes([seg[1], seg[2]]) as usize;
        self.width = u16::from_be_bytes([seg[3], seg[4]]) as usize;
        if self.height == 0 {
            return Err(JpegError::Unsupported(
                "height given by a DNL marker".into(),
            ));
        }
        if self.width == 0 {
            return Err(JpegError::Corrupt("image width 0".into()));
        }
        let n = seg[5] as usize;
        if seg.len() < 6 + 3 * n {
            return Err(JpegError::Truncated("frame header"));
        }
        if n != 1 && n != 3 {
            return Err(JpegError::Unsupported(format!(
                "{n} components{}",
                if n == 4 { " (CMYK/YCCK)" } else { "" }
            )));
        }
        self.progressive = progressive;
        for c in seg[6..6 + 3 * n].chunks(3) {
            let (h, v) = ((c[1] >> 4) as usize, (c[1] & 15) as usize);
            if !(1..=4).contains(&h) || !(1..=4).contains(&v) || c[2] > 3 {
                return Err(JpegError::Corrupt("bad component parameters".into()));
            }
            self.comps.push(Component {
                id: c[0],
                h,
                v,
                quant_index: c[2] as usize,
                ..Component::default()
            });
        }
        self.h_max = self.comps.iter().map(|c| c.h).max().unwrap_or(1);
        self.v_max = self.comps.iter().map(|c| c.v).max().unwrap_or(1);
        self.mcus_x = self.width.div_ceil(8 * self.h_max);
        self.mcus_y = self.height.div_ceil(8 * self.v_max);
        for c in &mut self.comps {
            c.width = (self.width * c.h).div_ceil(self.h_max);
            c.height = (self.height * c.v).div_ceil(self.v_max);
            c.blocks_w = self.mcus_x * c.h;
            c.blocks_h = self.mcus_y * c.v;
            c.coefs = vec![0; c.blocks_w * c.blocks_h * 64];
        }
        Ok(())
    }

    fn quant_tables(&mut self, mut seg: &[u8]) -> Result<()> {
        while !seg.is_empty() {
            let (precision, index) = (seg[0] >> 4, (seg[0] & 15) as usize);
            let size = if precision == 0 { 64 } else { 128 };
            if index > 3 || precision > 1 || seg.len() < 1 + size {
                return Err(JpegError::Corrupt("bad quantisation table".into()));
            }
            let mut table = [0u16; 64];
            for (k, &natural) in NATURAL[..64].iter().enumerate() {
                table[natural] = if precision == 0 {
                    seg[1 + k] as u16
                } else {
                    u16::from_be_bytes([seg[1 + 2 * k], seg[2 + 2 * k]])
                };
            }
            self.quant[index] = Some(table);
            seg = &seg[1 + size..];
        }
        Ok(())
    }

    fn huffman_tables(&mut self, mut seg: &[u8]) -> Result<()> {
        while !seg.is_empty() {
            if seg.len() < 17 {
                return Err(JpegError::Truncated("Huffman table"));
            }
            let (class, index) = (seg[0] >> 4, (seg[0] & 15) as usize);
            let counts = &seg[1..17];
            let n: usize = counts.iter().map(|&c| c as usize).sum();
            if class > 1 || index > 3 || n > 256 || seg.len() < 17 + n {
                return Err(JpegError::Corrupt("bad Huffman table".into()));
            }
            let table = Huffman::new(counts, seg[17..17 + n].to_vec())?;
            if class == 0 {
                self.dc_tables[index] = Some(table);
            } else {
                self.ac_tables[index] = Some(table);
            }
            seg = &seg[17 + n..];
        }
        Ok(())
    }

    /// Decodes one scan whose entropy-coded data starts at `pos`; returns the position after it.
    fn scan(&mut self, seg: &[u8], data: &[u8], pos: usize) -> Result<usize> {
        if self.comps.is_empty() {
            return Err(JpegError::Corrupt("scan before the frame header".into()));
        }
        let n = *seg.first().ok_or(JpegError::Truncated("scan header"))? as usize;
        if seg.len() < 4 + 2 * n || n == 0 || n > 4 {
            return Err(JpegError::Corrupt("bad scan header".into()));
        }
        let mut comps = Vec::with_capacity(n);
        for c in seg[1..1 + 2 * n].chunks(2) {
            let comp = self
                .comps
                .iter()
                .position(|k| k.id == c[0])
                .ok_or_else(|| {
                    JpegError::Corrupt(format!("scan names unknown component {}", c[0]))
                })?;
            comps.push(ScanComponent {
                comp,
                dc: (c[1] >> 4) as usize & 3,
                ac: (c[1] & 15) as usize & 3,
            });
        }
        let p = &seg[1 + 2 * n..];
        let (ss, se, ah, al) = (
            p[0] as usize,
            p[1] as usize,
            (p[2] >> 4) as u32,
            (p[2] & 15) as u32,
        );
        let kind = if !self.progressive {
            ScanKind::Sequential
        } else {
            let ok = ss <= se && se <= 63 && al <= 13 && (ss == 0) == (se == 0);
            if !ok || (ss > 0 && n != 1) {
                return Err(JpegError::Corrupt("bad progression parameters".into()));
            }
            match (ss == 0, ah == 0) {
                (true, true) => ScanKind::DcFirst,
                (true, false) => ScanKind::DcRefine,
                (false, true) => ScanKind::AcFirst,
                (false, false) => ScanKind::AcRefine,
            }
        };
        for sc in &comps {
            let needs_dc = matches!(kind, ScanKind::Sequential | ScanKind::DcFirst);
            let needs_ac = matches!(
                kind,
                ScanKind::Sequential | ScanKind::AcFirst | ScanKind::AcRefine
            );
            if (needs_dc && self.dc_tables[sc.dc].is_none())
                || (needs_ac && self.ac_tables[sc.ac].is_none())
            {
                return Err(JpegError::Corrupt(
                    "scan uses an undefined Huffman table".into(),
                ));
            }
            let c = &mut self.comps[sc.comp];
            if c.quant.is_none() {
                c.quant = Some(self.quant[c.quant_index].ok_or_else(|| {
                    JpegError::Corrupt(format!("quantisation table {} undefined", c.quant_index))
                })?);
            }
        }
        self.scans += 1;
        let mut ac_scan = AcScan {
            start: ss,
            end: se,
            shift: al,
            eob_run: 0,
        };

        // Blocks in decoding order: a lone component covers only its own blocks, several
        // are interleaved MCU by MCU.
        let (units_x, units_y) = if n == 1 {
            let c = &self.comps[comps[0].comp];
            (c.width.div_ceil(8), c.height.div_ceil(8))
        } else {
            (self.mcus_x, self.mcus_y)
        };
        let mut bits = BitReader::new(data, pos);
        let mut dc_pred = [0i32; 4];
        let mut restarts = 0;
        for unit in 0..units_x * units_y {
            if self.restart_interval > 0 && unit > 0 && unit % self.restart_interval == 0 {
                bits.restart(restarts)?;
                restarts += 1;
                dc_pred = [0; 4];
                ac_scan.eob_run = 0;
            }
            let (ux, uy) = (unit % units_x, unit / units_x);
            for (slot, sc) in comps.iter().enumerate() {
                let c = &mut self.comps[sc.comp];
                let (bh, bv) = if n == 1 { (1, 1) } else { (c.h, c.v) };
                for by in 0..bv {
                    for bx in 0..bh {
                        let (x, y) = (ux * bh + bx, uy * bv + by);
                        let start = (y * c.blocks_w + x) * 64;
                        let block = &mut c.coefs[start..start + 64];
                        match kind {
                            ScanKind::Sequential => {
                                let dc = self.dc_tables[sc.dc].as_ref().expect("checked");
                                let ac = self.ac_tables[sc.ac].as_ref().expect("checked");
                                decode_sequential(&mut bits, dc, ac, &mut dc_pred[slot], block)?
                            }
                            ScanKind::DcFirst => {
                                let dc = self.dc_tables[sc.dc].as_ref().expect("checked");
                                let diff = decode_dc_diff(&mut bits, dc)?;
                                dc_pred[slot] = dc_pred[slot].wrapping_add(diff);
                                block[0] = (dc_pred[slot] << al) as i16;
                            }
                            ScanKind::DcRefine => {
                                if bits.bit() {
                                    block[0] |= 1 << al;
                                }
                            }
                            ScanKind::AcFirst => {
                                let ac = self.ac_tables[sc.ac].as_ref().expect("checked");
                                ac_scan.decode_first(&mut bits, ac, block)?
                            }
                            ScanKind::AcRefine => {
                                let ac = self.ac_tables[sc.ac].as_ref().expect("checked");
                                ac_scan.decode_refine(&mut bits, ac, block)?
                            }
                        }
                    }
                }
            }
            if bits.overrun {
                return Err(JpegError::Truncated("entropy-coded data ends early"));
            }
        }
        Ok(bits.pos)
    }

    /// IDCT, upsampling and colour conversion of the decoded coefficients.
    fn finish(self) -> Result<RgbPixels> {
        if self.scans == 0 {
            return Err(JpegError::Corrupt("no image data (no scan)".into()));
        }
        let (w, h) = (self.width, self.height);
        let planes: Vec<Plane> = self.comps.iter().map(Plane::from_component).collect();
        let methods = self
            .comps
            .iter()
            .map(|c| Upsample::choose(c, self.h_max, self.v_max))
            .collect::<Result<Vec<_>>>()?;
        let rgb_space = self.comps.len() == 3 && self.is_rgb();
        let tables = ColourTables::new();
        let mut rows = vec![vec![0u8; w]; self.comps.len()];
        let mut colsum = vec![0i32; w];
        let mut out = vec![0u8; w * h * 3];
        for y in 0..h {
            for (i, plane) in planes.iter().enumerate() {
                methods[i].row(plane, y, &mut rows[i], &mut colsum);
            }
            let o = &mut out[y * w * 3..(y + 1) * w * 3];
            match (rows.as_slice(), rgb_space) {
                ([gray], _) => {
                    for (px, &g) in o.chunks_exact_mut(3).zip(&gray[..w]) {
                        px.fill(g);
                    }
                }
                ([r, g, b], true) => {
                    for (x, px) in o.chunks_exact_mut(3).enumerate() {
                        px.copy_from_slice(&[r[x], g[x], b[x]]);
                    }
                }
                ([y_row, cb, cr], false) => tables.convert(&y_row[..w], &cb[..w], &cr[..w], o),
                _ => unreachable!("1 or 3 components"),
            }
        }
        Ok(RgbPixels {
            width: w as u32,
            height: h as u32,
            rgb: out,
        })
    }

    /// libjpeg's guess of an untransformed RGB file among three-component ones.
    fn is_rgb(&self) -> bool {
        if self.saw_jfif {
            return false;
        }
        if let Some(t) = self.adobe_transform {
            return t == 0;
        }
        let ids: Vec<u8> = self.comps.iter().map(|c| c.id).collect();
        ids == b"RGB"
    }
}

#[derive(Clone, Copy)]
enum ScanKind {
    Sequential,
    DcFirst,
    DcRefine,
    AcFirst,
    AcRefine,
}

/// A progressive AC scan: its spectral band `start..=end` (zigzag positions), point
/// transform `shift`, and the run of blocks left with no further coefficients in the band.
struct AcScan {
    start: usize,
    end: usize,
    shift: u32,
    eob_run: u32,
}

fn decode_dc_diff(bits: &mut BitReader, dc: &Huffman) -> Result<i32> {
    let s = dc.decode(bits)? as u32;
    if s > 16 {
        return Err(JpegError::Corrupt("bad DC magnitude category".into()));
    }
    Ok(bits.signed(s))
}

fn decode_sequential(
    bits: &mut BitReader,
    dc: &Huffman,
    ac: &Huffman,
    pred: &mut i32,
    block: &mut [i16],
) -> Result<()> {
    *pred = pred.wrapping_add(decode_dc_diff(bits, dc)?);
    block[0] = *pred as i16;
    let mut k = 1;
    while k < 64 {
        let rs = ac.decode(bits)?;
        let (run, size) = ((rs >> 4) as usize, (rs & 15) as u32);
        if size != 0 {
            k += run;
            block[NATURAL[k]] = bits.signed(size) as i16;
            k += 1;
        } else if run == 15 {
            k += 16;
        } else {
            break;
        }
    }
    Ok(())
}

impl AcScan {
    fn decode_first(
        &mut self,
        bits: &mut BitReader,
        ac: &Huffman,
        block: &mut [i16],
    ) -> Result<()> {
        if self.eob_run > 0 {
            self.eob_run -= 1;
            return Ok(());
        }
        let mut k = self.start;
        while k <= self.end {
            let rs = ac.decode(bits)?;
            let (run, size) = ((rs >> 4) as u32, (rs & 15) as u32);
            if size != 0 {
                k += run as usize;
                block[NATURAL[k]] = (bits.signed(size) << self.shift) as i16;
            } else if run == 15 {
                k += 15;
            } else {
                self.eob_run = (1 << run) + bits.bits(run) as u32 - 1;
                break;
            }
            k += 1;
        }
        Ok(())
    }

    /// T.81 G.1.2.3: a correction bit for every coefficient already non-zero, new coefficients
    /// of magnitude `1 << shift` placed after `run` still-zero ones.
    fn decode_refine(
        &mut self,
        bits: &mut BitReader,
        ac: &Huffman,
        block: &mut [i16],
    ) -> Result<()> {
        let (ss, se, al) = (self.start, self.end, self.shift);
        let plus = 1i16 << al;
        let minus = -1i16 << al;
        let refine = |bits: &mut BitReader, coef: &mut i16| {
            if bits.bit() && *coef & plus == 0 {
                *coef = coef.wrapping_add(if *coef >= 0 { plus } else { minus });
            }
        };
        let mut k = ss;
        if self.eob_run == 0 {
            while k <= se {
                let rs = ac.decode(bits)?;
                let (mut run, size) = ((rs >> 4) as i32, rs & 15);
                let mut value = 0i16;
                if size != 0 {
                    value = if bits.bit() { plus } else { minus };
                } else if run != 15 {
                    self.eob_run = (1 << run) + bits.bits(run as u32) as u32;
                    break;
                }
                while k <= se {
                    let coef = &mut block[NATURAL[k]];
                    if *coef != 0 {
                        refine(bits, coef);
                    } else {
                        run -= 1;
                        if run < 0 {
                            break;
                        }
                    }
                    k += 1;
                }
                if value != 0 {
                    block[NATURAL[k]] = value;
                }
                k += 1;
            }
        }
        if self.eob_run > 0 {
            while k <= se {
                let coef = &mut block[NATURAL[k]];
                if *coef != 0 {
                    refine(bits, coef);
                }
                k += 1;
            }
            self.eob_run -= 1;
        }
        Ok(())
    }
}

/// One component's samples after the IDCT, MCU-padded.
struct Plane {
    samples: Vec<u8>,
    stride: usize,
    /// Real (unpadded) size, which bounds the upsampling neighbours.
    width: usize,
    height: usize,
}

impl Plane {
    fn from_component(c: &Component) -> Plane {
        let stride = c.blocks_w * 8;
        let mut samples = vec![0u8; stride * c.blocks_h * 8];
        // Never-scanned components keep zero coefficients, which give mid-grey whatever the
        // table, as in libjpeg.
        let quant = c.quant.unwrap_or([0; 64]);
        for by in 0..c.height.div_ceil(8) {
            for bx in 0..c.width.div_ceil(8) {
                let start = (by * c.blocks_w + bx) * 64;
                let block: &[i16; 64] = c.coefs[start..start + 64].try_into().expect("64");
                idct_islow(
                    block,
                    &quant,
                    &mut samples[by * 8 * stride + bx * 8..],
                    stride,
                );
            }
        }
        Plane {
            samples,
            stride,
            width: c.width,
            height: c.height,
        }
    }

    fn row(&self, y: usize) -> &[u8] {
        &self.samples[y * self.stride..y * self.stride + self.width]
    }
}

const CONST_BITS: u32 = 13;
const PASS1_BITS: u32 = 2;
const FIX_0_298631336: i64 = 2446;
const FIX_0_390180644: i64 = 3196;
const FIX_0_541196100: i64 = 4433;
const FIX_0_765366865: i64 = 6270;
const FIX_0_899976223: i64 = 7373;
const FIX_1_175875602: i64 = 9633;
const FIX_1_501321110: i64 = 12299;
const FIX_1_847759065: i64 = 15137;
const FIX_1_961570560: i64 = 16069;
const FIX_2_053119869: i64 = 16819;
const FIX_2_562915447: i64 = 20995;
const FIX_3_072711026: i64 = 25172;

/// Rounding right shift.
#[inline]
fn descale(x: i64, n: u32) -> i64 {
    (x + (1 << (n - 1))) >> n
}

/// One 8-point islow IDCT on `v` (natural order, stride 1); outputs are the unshifted
/// butterfly sums `[t10 + t3, t11 + t2, t12 + t1, t13 + t0, t13 - t0, ...]`.
#[inline]
fn idct_1d(v: [i64; 8]) -> [i64; 8] {
    // Even part: rotation by sqrt(2) * c6 of inputs 2 and 6.
    let z1 = (v[2] + v[6]) * FIX_0_541196100;
    let t2 = z1 - v[6] * FIX_1_847759065;
    let t3 = z1 + v[2] * FIX_0_765366865;
    let t0 = (v[0] + v[4]) << CONST_BITS;
    let t1 = (v[0] - v[4]) << CONST_BITS;
    let (t10, t13, t11, t12) = (t0 + t3, t0 - t3, t1 + t2, t1 - t2);
    // Odd part on inputs 7, 5, 3, 1.
    let (o0, o1, o2, o3) = (v[7], v[5], v[3], v[1]);
    let z5 = (o0 + o2 + o1 + o3) * FIX_1_175875602;
    let z1 = -(o0 + o3) * FIX_0_899976223;
    let z2 = -(o1 + o2) * FIX_2_562915447;
    let z3 = -(o0 + o2) * FIX_1_961570560 + z5;
    let z4 = -(o1 + o3) * FIX_0_390180644 + z5;
    let o0 = o0 * FIX_0_298631336 + z1 + z3;
    let o1 = o1 * FIX_2_053119869 + z2 + z4;
    let o2 = o2 * FIX_3_072711026 + z2 + z3;
    let o3 = o3 * FIX_1_501321110 + z1 + z4;
    [
        t10 + o3,
        t11 + o2,
        t12 + o1,
        t13 + o0,
        t13 - o0,
        t12 - o1,
        t11 - o2,
        t10 - o3,
    ]
}

/// Dequantisation and libjpeg's islow IDCT of one block into 8 rows of `out` (stride
/// `stride`): columns first, results kept with `PASS1_BITS` extra bits, then rows.
fn idct_islow(coef: &[i16; 64], quant: &[u16; 64], out: &mut [u8], stride: usize) {
    let mut ws = [0i32; 64];
    for col in 0..8 {
        let v: [i64; 8] =
            std::array::from_fn(|row| coef[row * 8 + col] as i64 * quant[row * 8 + col] as i64);
        if v[1..].iter().all(|&x| x == 0) {
            // Same result as the full transform, cheaper.
            let dc = (v[0] << PASS1_BITS) as i32;
            for row in 0..8 {
                ws[row * 8 + col] = dc;
            }
            continue;
        }
        for (row, x) in idct_1d(v).into_iter().enumerate() {
            ws[row * 8 + col] = descale(x, CONST_BITS - PASS1_BITS) as i32;
        }
    }
    for row in 0..8 {
        let w = &ws[row * 8..row * 8 + 8];
        let o = &mut out[row * stride..row * stride + 8];
        if w[1..].iter().all(|&x| x == 0) {
            o.fill(sample(descale(w[0] as i64, PASS1_BITS + 3)));
            continue;
        }
        let r = idct_1d(std::array::from_fn(|i| w[i] as i64));
        for (dst, x) in o.iter_mut().zip(r) {
            *dst = sample(descale(x, CONST_BITS + PASS1_BITS + 3));
        }
    }
}

/// Level shift and clamp of an IDCT output.
#[inline]
fn sample(x: i64) -> u8 {
    (x + 128).clamp(0, 255) as u8
}

/// libjpeg-turbo's per-component upsampler choice (`jinit_upsampler` with fancy upsampling on).
#[derive(Clone, Copy, Debug)]
enum Upsample {
    Full,
    H2V1Fancy,
    H1V2Fancy,
    H2V2Fancy,
    /// Replication by integral factors.
    Box {
        h: usize,
        v: usize,
    },
}

impl Upsample {
    fn choose(c: &Component, h_max: usize, v_max: usize) -> Result<Upsample> {
        Ok(match (c.h, c.v) {
            (h, v) if h == h_max && v == v_max => Upsample::Full,
            (h, v) if 2 * h == h_max && v == v_max && c.width > 2 => Upsample::H2V1Fancy,
            (h, v) if h == h_max && 2 * v == v_max => Upsample::H1V2Fancy,
            (h, v) if 2 * h == h_max && 2 * v == v_max && c.width > 2 => Upsample::H2V2Fancy,
            (h, v) if h_max.is_multiple_of(h) && v_max.is_multiple_of(v) => Upsample::Box {
                h: h_max / h,
                v: v_max / v,
            },
            (h, v) => {
                return Err(JpegError::Unsupported(format!(
                    "fractional sampling ratio ({h}x{v} against {h_max}x{v_max})"
                )))
            }
        })
    }

    /// Output row `y` of the component at full resolution into `out` (image width);
    /// `colsum` is scratch of at least the component's width.
    fn row(self, p: &Plane, y: usize, out: &mut [u8], colsum: &mut [i32]) {
        let w = out.len();
        match self {
            Upsample::Full => out.copy_from_slice(&p.row(y)[..w]),
            Upsample::Box { h, v } => {
                let src = p.row(y / v);
                for (x, o) in out.iter_mut().enumerate() {
                    *o = src[x / h];
                }
            }
            Upsample::H2V1Fancy => {
                let a = p.row(y);
                let last = a.len() - 1;
                for (x, pair) in out.chunks_mut(2).enumerate() {
                    let s = 3 * a[x] as i32;
                    pair[0] = if x == 0 {
                        a[0]
                    } else {
                        ((s + a[x - 1] as i32 + 1) >> 2) as u8
                    };
                    if let Some(right) = pair.get_mut(1) {
                        *right = if x == last {
                            a[x]
                        } else {
                            ((s + a[x + 1] as i32 + 2) >> 2) as u8
                        };
                    }
                }
            }
            Upsample::H1V2Fancy => {
                let (near, far, bias) = vertical_pair(p, y);
                for ((o, &a), &b) in out.iter_mut().zip(near).zip(far) {
                    *o = ((3 * a as i32 + b as i32 + bias) >> 2) as u8;
                }
            }
            Upsample::H2V2Fancy => {
                let (near, far, _) = vertical_pair(p, y);
                let sums = &mut colsum[..near.len()];
                for ((s, &a), &b) in sums.iter_mut().zip(near).zip(far) {
                    *s = 3 * a as i32 + b as i32;
                }
                let last = sums.len() - 1;
                for (x, pair) in out.chunks_mut(2).enumerate() {
                    let s = 3 * sums[x];
                    let left = if x == 0 { sums[0] } else { sums[x - 1] };
                    pair[0] = ((s + left + 8) >> 4) as u8;
                    if let Some(o) = pair.get_mut(1) {
                        let right = if x == last { sums[x] } else { sums[x + 1] };
                        *o = ((s + right + 7) >> 4) as u8;
                    }
                }
            }
        }
    }
}

/// For vertical 2x upsampling of output row `y`: the nearer input row, the next nearer one
/// (above for even rows, below for odd, edge rows replicated) and libjpeg's rounding bias.
fn vertical_pair(p: &Plane, y: usize) -> (&[u8], &[u8], i32) {
    let iy = y / 2;
    if y.is_multiple_of(2) {
        (p.row(iy), p.row(iy.saturating_sub(1)), 1)
    } else {
        (p.row(iy), p.row((iy + 1).min(p.height - 1)), 2)
    }
}

/// libjpeg's YCbCr -> RGB tables (`jdcolor.c`): 16 fractional bits, rounded per table.
struct ColourTables {
    cr_r: [i32; 256],
    cb_b: [i32; 256],
    cr_g: [i32; 256],
    cb_g: [i32; 256],
}

impl ColourTables {
    fn new() -> Self {
        const SCALE: u32 = 16;
        const HALF: i64 = 1 << (SCALE - 1);
        let fix = |x: f64| (x * (1i64 << SCALE) as f64 + 0.5) as i64;
        let mut t = ColourTables {
            cr_r: [0; 256],
            cb_b: [0; 256],
            cr_g: [0; 256],
            cb_g: [0; 256],
        };
        for i in 0..256 {
            let x = i as i64 - 128;
            t.cr_r[i] = ((fix(1.40200) * x + HALF) >> SCALE) as i32;
            t.cb_b[i] = ((fix(1.77200) * x + HALF) >> SCALE) as i32;
            t.cr_g[i] = (-fix(0.71414) * x) as i32;
            t.cb_g[i] = (-fix(0.34414) * x + HALF) as i32;
        }
        t
    }

    fn convert(&self, y: &[u8], cb: &[u8], cr: &[u8], out: &mut [u8]) {
        for (((px, &y), &cb), &cr) in out.chunks_exact_mut(3).zip(y).zip(cb).zip(cr) {
            let (y, cb, cr) = (y as i32, cb as usize, cr as usize);
            let g = (self.cb_g[cb] + self.cr_g[cr]) >> 16;
            px[0] = (y + self.cr_r[cr]).clamp(0, 255) as u8;
            px[1] = (y + g).clamp(0, 255) as u8;
            px[2] = (y + self.cb_b[cb]).clamp(0, 255) as u8;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::{Path, PathBuf};

    /// Written by `scripts/fixtures/jpeg_fixtures.py` (Pillow 12.0.0, its libjpeg-turbo).
    const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/jpeg");

    fn fixture(name: &str) -> PathBuf {
        Path::new(FIXTURES).join(name)
    }

    #[derive(serde::Deserialize)]
    struct Case {
        name: String,
        width: u32,
        height: u32,
        covers: String,
    }

    #[test]
    fn fixtures_decode_to_pillows_bytes() {
        let cases: Vec<Case> =
            serde_json::from_str(&std::fs::read_to_string(fixture("cases.json")).unwrap()).unwrap();
        assert!(cases.len() >= 14);
        let mut failures = Vec::new();
        for case in &cases {
            let jpg = std::fs::read(fixture(&format!("{}.jpg", case.name))).unwrap();
            let want = std::fs::read(fixture(&format!("{}.rgb", case.name))).unwrap();
            let got = decode_rgb(&jpg).unwrap_or_else(|e| panic!("{}: {e}", case.name));
            assert_eq!(
                (got.width, got.height),
                (case.width, case.height),
                "{}",
                case.name
            );
            let differing = got.rgb.iter().zip(&want).filter(|(a, b)| a != b).count();
            if differing > 0 || got.rgb.len() != want.len() {
                failures.push(format!(
                    "{} ({}): {differing} of {} bytes differ",
                    case.name,
                    case.covers,
                    want.len()
                ));
            }
        }
        assert!(failures.is_empty(), "{failures:#?}");
    }

    #[test]
    fn unsupported_and_broken_files_say_why() {
        let cmyk = std::fs::read(fixture("cmyk.jpg")).unwrap();
        let e = decode_rgb(&cmyk).unwrap_err().to_string();
        assert!(e.contains("4 components (CMYK/YCCK)"), "{e}");
        assert!(matches!(decode_rgb(b"\x89PNG"), Err(JpegError::NotJpeg)));
        // Cut inside the entropy-coded data: an error, not zero-filled pixels.
        let jpg = std::fs::read(fixture("420_odd.jpg")).unwrap();
        let e = decode_rgb(&jpg[..jpg.len() * 2 / 3]).unwrap_err();
        assert!(matches!(e, JpegError::Truncated(_)), "{e}");
        // Arithmetic coding: patch SOF0 into SOF9.
        let mut arith = jpg.clone();
        let sof = arith.windows(2).position(|w| w == [0xFF, 0xC0]).unwrap();
        arith[sof + 1] = 0xC9;
        let e = decode_rgb(&arith).unwrap_err().to_string();
        assert!(e.contains("SOF9 (arithmetic coding)"), "{e}");
        // A wrong restart marker number.
        let mut rst = std::fs::read(fixture("420_restart_blocks.jpg")).unwrap();
        let first = rst.windows(2).position(|w| w == [0xFF, 0xD0]).unwrap();
        rst[first + 1] = 0xD3;
        let e = decode_rgb(&rst).unwrap_err().to_string();
        assert!(
            e.contains("expected restart marker RST0, found 0xFFD3"),
            "{e}"
        );
    }

    #[test]
    fn corrupted_files_give_errors_or_pixels_never_panics() {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let mut errors = 0;
        for entry in std::fs::read_dir(FIXTURES).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_none_or(|e| e != "jpg") {
                continue;
            }
            let jpg = std::fs::read(&path).unwrap();
            for _ in 0..300 {
                let mut bad = jpg.clone();
                for _ in 0..1 + next() % 4 {
                    let at = (next() % bad.len() as u64) as usize;
                    bad[at] = next() as u8;
                }
                errors += decode_rgb(&bad).is_err() as usize;
            }
        }
        assert!(errors > 0);
    }

    #[test]
    fn huffman_tables_that_overflow_their_lengths_are_rejected() {
        let mut counts = [0u8; 16];
        counts[0] = 2; // two 1-bit codes: the second is all ones
        assert!(Huffman::new(&counts, vec![1, 2]).is_err());
        counts[0] = 3;
        assert!(Huffman::new(&counts, vec![1, 2, 3]).is_err());
        counts[0] = 1;
        counts[1] = 1;
        assert!(Huffman::new(&counts, vec![1, 2]).is_ok());
    }

    #[test]
    fn zigzag_table_is_the_standard_one() {
        assert_eq!(NATURAL[..10], [0, 1, 8, 16, 9, 2, 3, 10, 17, 24]);
        assert_eq!(NATURAL[60..64], [47, 55, 62, 63]);
        let mut seen = NATURAL[..64].to_vec();
        seen.sort_unstable();
        assert_eq!(seen, (0..64).collect::<Vec<_>>());
    }
}
