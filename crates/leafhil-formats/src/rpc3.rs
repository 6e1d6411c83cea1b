//! MTS RPC-III time histories (`.rsp` responses, `.drv` drives, `.tim`): a header of
//! 512-byte blocks, each four 128-byte parameters (a 32-byte key, a 96-byte value, both
//! ASCII padded with NUL), then the channels' data in groups — for each group, every
//! channel's `PTS_PER_GROUP` points in turn — as int16 (engineering value = integer ×
//! `SCALE.CHAN_n`) or IEEE float32, little-endian.
//!
//! The first three parameters are `FORMAT`, `NUM_HEADER_BLOCKS` and `NUM_PARAMS`, in that
//! order; a reader here needs `CHANNELS`, `DELTA_T`, `FRAMES`, `PTS_PER_FRAME`,
//! `PTS_PER_GROUP`, and per channel `DESC.CHAN_n` and (for int16) `SCALE.CHAN_n`. `SAMPLES`,
//! which the `rpc3-file` package writes, cuts the last frame's padding. Big-endian and ASCII
//! files are refused, as are data types other than `SHORT_INTEGER` and `FLOATING_POINT`.
//! `HALF_FRAMES` and `REPEATS` (drive-file playback hints) are read as parameters and not
//! applied.
//!
//! Owns: the bytes. Must not: know ports, units' meaning or the loop's tick.

use std::io::{self, Read, Write};

use thiserror::Error;

/// One header block \[bytes\].
pub const BLOCK: usize = 512;
/// One parameter: key and value \[bytes\].
const PARAM: usize = 128;
const KEY: usize = 32;
/// Header blocks a reader accepts at most (MTS documents 256; `rpc3-file` reads 1024).
pub const MAX_HEADER_BLOCKS: u64 = 1024;
/// Channels a reader accepts at most.
pub const MAX_CHANNELS: u64 = 4096;
/// The largest data group (every channel's `PTS_PER_GROUP` points) a reader accepts
/// \[bytes\]: what it holds in memory at once.
pub const MAX_GROUP_BYTES: u64 = 256 << 20;
/// The full scale of int16 data `rpc3-file` and MTS tools write (2^15 − 16).
pub const INT_FULL_SCALE: f64 = 32_752.0;
/// Points per frame (and per group) this writer uses.
pub const WRITE_PTS: usize = 1024;

/// Why an RPC-III file could not be read or written.
#[derive(Debug, Error)]
pub enum Rpc3Error {
    /// A header parameter or the data is wrong.
    #[error("byte {offset}: {reason}")]
    Bad {
        /// Bytes from the start of the file.
        offset: u64,
        /// What is wrong: the key and the value.
        reason: String,
    },
    /// The file could not be read or written.
    #[error("byte {offset}: {cause}")]
    Io {
        /// Bytes from the start of the file where it happened.
        offset: u64,
        /// The operating system's error.
        cause: io::Error,
    },
    /// What the writer was given cannot be written.
    #[error("{0}")]
    Invalid(String),
}

fn bad(offset: u64, reason: impl Into<String>) -> Rpc3Error {
    Rpc3Error::Bad {
        offset,
        reason: reason.into(),
    }
}

/// How the samples are stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DataType {
    /// `SHORT_INTEGER`: int16 × the channel's scale.
    Int16,
    /// `FLOATING_POINT`: IEEE float32.
    Float32,
}

impl DataType {
    /// Bytes per point.
    pub fn size(self) -> u64 {
        match self {
            Self::Int16 => 2,
            Self::Float32 => 4,
        }
    }
    fn key(self) -> &'static str {
        match self {
            Self::Int16 => "SHORT_INTEGER",
            Self::Float32 => "FLOATING_POINT",
        }
    }
}

/// One channel's description.
#[derive(Debug, Clone, PartialEq)]
pub struct Channel {
    /// `DESC.CHAN_n`.
    pub name: String,
    /// `UNITS.CHAN_n` (empty when absent).
    pub unit: String,
    /// `SCALE.CHAN_n`: engineering units per int16 count (1 for float data).
    pub scale: f64,
    /// `LOWER_LIMIT.CHAN_n`, `UPPER_LIMIT.CHAN_n` (NaN when absent).
    pub limits: (f64, f64),
}

/// A parsed and checked header.
#[derive(Debug, Clone)]
pub struct Header {
    /// Every parameter, in file order, as text.
    pub params: Vec<(String, String)>,
    /// Storage of the points.
    pub data_type: DataType,
    /// Sample interval \[s\].
    pub delta_t: f64,
    /// `FRAMES`.
    pub frames: u64,
    /// `PTS_PER_FRAME`.
    pub pts_per_frame: u64,
    /// `PTS_PER_GROUP`.
    pub pts_per_group: u64,
    /// The samples per channel that hold data (`SAMPLES`, else `FRAMES × PTS_PER_FRAME`).
    pub samples: u64,
    /// The channels, in order (channel n is `channels[n - 1]`).
    pub channels: Vec<Channel>,
    /// The header's size \[bytes\]: where the data starts.
    pub header_bytes: u64,
}

impl Header {
    /// The value of `key`, if the header has it.
    pub fn get(&self, key: &str) -> Option<&str> {
        self.params
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }

    /// Groups of data the file holds.
    pub fn groups(&self) -> u64 {
        let fpg = self.pts_per_group / self.pts_per_frame;
        self.frames.div_ceil(fpg)
    }

    /// The data's size by the header \[bytes\] (checked not to overflow when parsed).
    pub fn data_bytes(&self) -> u64 {
        self.groups() * self.pts_per_group * self.channels.len() as u64 * self.data_type.size()
    }

    /// Checks a file of `len` bytes holds the data the header describes: not less, and not
    /// a channel's group or more beyond it (a header that undercounts its channels or frames).
    pub fn check_len(&self, len: u64) -> Result<(), Rpc3Error> {
        let need = self.header_bytes + self.data_bytes();
        if len < need {
            return Err(bad(
                len,
                format!(
                    "truncated: the header's {} channels × {} frames of {} points ({}) need {need} \
                     bytes, the file has {len}",
                    self.channels.len(),
                    self.frames,
                    self.pts_per_frame,
                    self.data_type.key()
                ),
            ));
        }
        if len - need >= self.pts_per_group * self.data_type.size() {
            return Err(bad(
                need,
                format!(
                    "{} bytes past the data the header describes ({} channels, {} frames): \
                     CHANNELS or FRAMES is wrong",
                    len - need,
                    self.channels.len(),
                    self.frames
                ),
            ));
        }
        Ok(())
    }
}

/// Latin-1 text of a NUL- and space-padded field.
fn field_text(b: &[u8]) -> String {
    let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
    b[..end]
        .iter()
        .map(|&c| char::from(c))
        .collect::<String>()
        .trim()
        .to_string()
}

/// Reads and checks the header, leaving `r` at the start of the data.
pub fn read_header(r: &mut impl Read) -> Result<Header, Rpc3Error> {
    let (params, blocks) = read_params(r)?;
    let p = Params(&params);
    if let Some((at, v)) = p.find("FILE_TYPE")
        && v != "TIME_HISTORY"
    {
        return Err(bad(
            at,
            format!("FILE_TYPE `{v}`: only TIME_HISTORY files are time series"),
        ));
    }
    let data_type = match p.find("DATA_TYPE") {
        None | Some((_, "SHORT_INTEGER")) => DataType::Int16,
        Some((_, "FLOATING_POINT")) => DataType::Float32,
        Some((at, v)) => {
            return Err(bad(
                at,
                format!("DATA_TYPE `{v}`: SHORT_INTEGER or FLOATING_POINT"),
            ));
        }
    };
    let dt_at = p.need("DELTA_T")?;
    let delta_t = real("DELTA_T", dt_at)?;
    if !(delta_t > 0.0 && delta_t <= 3600.0) {
        return Err(bad(
            dt_at.0,
            format!("DELTA_T {delta_t} s: expected more than 0, at most 3600"),
        ));
    }
    let shape = p.shape(data_type)?;
    let channels = p.channels(shape.nch, data_type)?;
    Ok(Header {
        data_type,
        delta_t,
        frames: shape.frames,
        pts_per_frame: shape.ppf,
        pts_per_group: shape.ppg,
        samples: shape.samples,
        channels,
        header_bytes: (blocks * BLOCK) as u64,
        params,
    })
}

/// Parameter `i` of header block(s) `b` as (key, value) text.
fn param(b: &[u8], i: usize) -> (String, String) {
    (
        field_text(&b[i * PARAM..i * PARAM + KEY]),
        field_text(&b[i * PARAM + KEY..(i + 1) * PARAM]),
    )
}

/// The value of parameter `i` of block `b`, which must be `key` (the file's first three).
fn expect(i: usize, key: &str, b: &[u8]) -> Result<String, Rpc3Error> {
    let (k, v) = param(b, i);
    if k != key {
        return Err(bad(
            (i * PARAM) as u64,
            format!(
                "not an RPC-III file: parameter {} must be `{key}`, not `{}`",
                i + 1,
                k.chars().take(32).collect::<String>()
            ),
        ));
    }
    Ok(v)
}

/// Parameter `key`'s value `v` (at byte `at`) as a whole number in `lo..=hi`.
fn int(at: u64, key: &str, v: &str, lo: u64, hi: u64) -> Result<u64, Rpc3Error> {
    v.parse::<u64>()
        .ok()
        .filter(|n| (lo..=hi).contains(n))
        .ok_or_else(|| {
            bad(
                at,
                format!("{key} `{v}`: expected a whole number {lo}–{hi}"),
            )
        })
}

/// Parameter `key`'s value `v` (at byte `at`) as a finite number.
fn real(key: &str, (at, v): (u64, &str)) -> Result<f64, Rpc3Error> {
    v.parse::<f64>()
        .ok()
        .filter(|x| x.is_finite())
        .ok_or_else(|| bad(at, format!("{key} `{v}` is not a finite number")))
}

/// The header's parameters, in file order, and its block count: the first block's FORMAT,
/// NUM_HEADER_BLOCKS and NUM_PARAMS checked, every key ASCII, none empty or twice.
fn read_params(r: &mut impl Read) -> Result<(Vec<(String, String)>, usize), Rpc3Error> {
    let mut first = vec![0u8; BLOCK];
    crate::read_exact_at(r, &mut first, 0, "the first header block")?;
    let format = expect(0, "FORMAT", &first)?;
    match format.as_str() {
        "BINARY" | "BINARY_IEEE_LITTLE_END" => {}
        "BINARY_IEEE_BIG_END" | "ASCII" => {
            return Err(bad(
                KEY as u64,
                format!("FORMAT `{format}` is not supported: little-endian binary only"),
            ));
        }
        _ => {
            return Err(bad(
                KEY as u64,
                format!("FORMAT `{format}` is not an RPC-III format"),
            ));
        }
    }
    let blocks = int(
        (PARAM + KEY) as u64,
        "NUM_HEADER_BLOCKS",
        &expect(1, "NUM_HEADER_BLOCKS", &first)?,
        1,
        MAX_HEADER_BLOCKS,
    )?;
    let nparams = int(
        (2 * PARAM + KEY) as u64,
        "NUM_PARAMS",
        &expect(2, "NUM_PARAMS", &first)?,
        4,
        blocks * 4,
    )?;
    let mut head = first;
    // At most MAX_HEADER_BLOCKS (1024) by the check above.
    let blocks = usize::try_from(blocks).unwrap_or(1);
    head.resize(blocks * BLOCK, 0);
    crate::read_exact_at(r, &mut head[BLOCK..], BLOCK as u64, "the header blocks")?;
    let mut params: Vec<(String, String)> = Vec::new();
    for i in 0..usize::try_from(nparams).unwrap_or(0) {
        let at = (i * PARAM) as u64;
        let kb = &head[i * PARAM..i * PARAM + KEY];
        if let Some(c) = kb
            .iter()
            .take_while(|&&c| c != 0)
            .position(|&c| !(0x20..0x7F).contains(&c))
        {
            return Err(bad(
                at + c as u64,
                format!("parameter {}'s key is not ASCII text", i + 1),
            ));
        }
        let (k, v) = param(&head, i);
        if k.is_empty() {
            return Err(bad(
                at,
                format!(
                    "parameter {} is empty, but NUM_PARAMS says {nparams}",
                    i + 1
                ),
            ));
        }
        if params.iter().any(|(p, _)| *p == k) {
            return Err(bad(at, format!("parameter `{k}` appears twice")));
        }
        params.push((k, v));
    }
    Ok((params, blocks))
}

/// The header's parameters, looked up by key.
struct Params<'a>(&'a [(String, String)]);

/// How the data is laid out: channels, points per frame and group, frames and samples.
struct Shape {
    nch: u64,
    ppf: u64,
    ppg: u64,
    frames: u64,
    samples: u64,
}

impl Params<'_> {
    /// Parameter `key`'s (byte of its value, value), if the header has it.
    fn find(&self, key: &str) -> Option<(u64, &str)> {
        self.0
            .iter()
            .position(|(k, _)| k == key)
            .map(|i| ((i * PARAM + KEY) as u64, self.0[i].1.as_str()))
    }

    /// [`Self::find`], an error where the header has no `key`.
    fn need(&self, key: &str) -> Result<(u64, &str), Rpc3Error> {
        self.find(key)
            .ok_or_else(|| bad(0, format!("the header has no `{key}`")))
    }

    /// The data's shape, bounded so that no file makes a reader allocate beyond a group.
    fn shape(&self, data_type: DataType) -> Result<Shape, Rpc3Error> {
        let (at, v) = self.need("CHANNELS")?;
        let nch = int(at, "CHANNELS", v, 1, MAX_CHANNELS)?;
        let (at, v) = self.need("PTS_PER_FRAME")?;
        let ppf = int(at, "PTS_PER_FRAME", v, 1, 1 << 20)?;
        let (at, v) = self.need("PTS_PER_GROUP")?;
        let ppg = int(at, "PTS_PER_GROUP", v, 1, 1 << 24)?;
        if ppg % ppf != 0 {
            return Err(bad(
                at,
                format!("PTS_PER_GROUP {ppg} is not a multiple of PTS_PER_FRAME {ppf}"),
            ));
        }
        let (at, v) = self.need("FRAMES")?;
        let frames = int(at, "FRAMES", v, 1, u64::from(u32::MAX))?;
        let total = frames
            .checked_mul(ppf)
            .filter(|t| {
                t.checked_mul(nch * data_type.size())
                    .is_some_and(|b| b < 1 << 44)
            })
            .ok_or_else(|| {
                bad(
                    at,
                    format!(
                        "FRAMES {frames} × PTS_PER_FRAME {ppf} × {nch} channels is beyond any file"
                    ),
                )
            })?;
        // A reader holds one group of every channel: bound it before anyone allocates it.
        let group_bytes = ppg * nch * data_type.size();
        if group_bytes > MAX_GROUP_BYTES {
            return Err(bad(
                at,
                format!(
                    "a data group of {nch} channels × {ppg} points is {group_bytes} bytes: at most \
                 {MAX_GROUP_BYTES}"
                ),
            ));
        }
        let samples = match self.find("SAMPLES") {
            Some((at, v)) => int(at, "SAMPLES", v, 1, total)?,
            None => total,
        };
        Ok(Shape {
            nch,
            ppf,
            ppg,
            frames,
            samples,
        })
    }

    /// The `nch` channels' names, units, scales and limits.
    fn channels(&self, nch: u64, data_type: DataType) -> Result<Vec<Channel>, Rpc3Error> {
        let mut channels = Vec::new();
        for n in 1..=nch {
            let (_, name) = self.need(&format!("DESC.CHAN_{n}"))?;
            let unit = self.find(&format!("UNITS.CHAN_{n}")).map_or("", |(_, v)| v);
            let key = format!("SCALE.CHAN_{n}");
            let scale = match (self.find(&key), data_type) {
                (Some(p), _) => real(&key, p)?,
                (None, DataType::Float32) => 1.0,
                (None, DataType::Int16) => {
                    return Err(bad(
                        0,
                        format!("the header has no `{key}` for its int16 data"),
                    ));
                }
            };
            if data_type == DataType::Int16 && scale == 0.0 {
                return Err(bad(
                    self.find(&key).map_or(0, |p| p.0),
                    format!("{key} is 0"),
                ));
            }
            let lim = |k: &str| {
                self.find(&format!("{k}.CHAN_{n}"))
                    .and_then(|(_, v)| v.parse::<f64>().ok())
                    .unwrap_or(f64::NAN)
            };
            channels.push(Channel {
                name: name.to_string(),
                unit: unit.to_string(),
                scale,
                limits: (lim("LOWER_LIMIT"), lim("UPPER_LIMIT")),
            });
        }
        Ok(channels)
    }
}

/// Reads the data after [`read_header`]: for each sample in order, the values (engineering
/// units, scale applied) of the channels `keep` (0-based) go to `sink`. One group in memory.
pub fn read_data(
    r: &mut impl Read,
    h: &Header,
    keep: &[usize],
    mut sink: impl FnMut(u64, &[f64]),
) -> Result<(), Rpc3Error> {
    if let Some(&k) = keep.iter().find(|&&k| k >= h.channels.len()) {
        return Err(Rpc3Error::Invalid(format!(
            "channel {} of a file with {}",
            k + 1,
            h.channels.len()
        )));
    }
    let size = usize::from(h.data_type == DataType::Float32) * 2 + 2;
    // At most 2^24 by the header's check.
    let ppg = usize::try_from(h.pts_per_group).unwrap_or(0);
    let mut group = vec![0u8; ppg * size * h.channels.len()];
    let mut row = vec![0.0; keep.len()];
    let mut at = h.header_bytes;
    let mut k = 0u64;
    for _ in 0..h.groups() {
        crate::read_exact_at(r, &mut group, at, "a data group")?;
        at += group.len() as u64;
        for p in 0..ppg {
            if k >= h.samples {
                return Ok(());
            }
            for (v, &c) in row.iter_mut().zip(keep) {
                let o = (c * ppg + p) * size;
                *v = match h.data_type {
                    DataType::Int16 => {
                        f64::from(i16::from_le_bytes([group[o], group[o + 1]]))
                            * h.channels[c].scale
                    }
                    DataType::Float32 => f64::from(f32::from_le_bytes([
                        group[o],
                        group[o + 1],
                        group[o + 2],
                        group[o + 3],
                    ])),
                };
            }
            sink(k, &row);
            k += 1;
        }
    }
    Ok(())
}

impl From<crate::Short> for Rpc3Error {
    fn from(s: crate::Short) -> Self {
        match s {
            crate::Short::Eof { offset, reason } => Self::Bad { offset, reason },
            crate::Short::Io { offset, cause } => Self::Io { offset, cause },
        }
    }
}

/// The int16 scale that puts the largest magnitude `max_abs` at [`INT_FULL_SCALE`] (as
/// `rpc3-file` and MTS tools choose it); 1 for an all-zero channel.
pub fn int16_scale(max_abs: f64) -> f64 {
    if max_abs > 0.0 && max_abs.is_finite() {
        max_abs / INT_FULL_SCALE
    } else {
        1.0
    }
}

/// A number as header text: shortest round trip, always with a `.` (readers take a value
/// without one for an integer), within the 96-byte field; 0 for a non-finite one.
fn num_text(x: f64) -> String {
    if !x.is_finite() {
        return "0.0".into();
    }
    let s = format!("{x}");
    if s.len() <= 96 {
        return if s.contains('.') { s } else { format!("{s}.0") };
    }
    let e = format!("{x:e}");
    if e.contains('.') {
        e
    } else {
        e.replacen('e', ".0e", 1)
    }
}

/// What a writer writes: the header's facts.
#[derive(Debug, Clone)]
pub struct Spec {
    /// Sample interval \[s\].
    pub delta_t: f64,
    /// Storage of the points.
    pub data_type: DataType,
    /// `TIME_TYPE`: `RESPONSE` or `DRIVE`.
    pub time_type: &'static str,
    /// The channels (for int16, each `scale` chosen so no value exceeds the full scale:
    /// [`int16_scale`]).
    pub channels: Vec<Channel>,
    /// Samples per channel the writer will be given.
    pub samples: u64,
    /// Extra parameters (`DATE`, `OPERATION`, …), written after the standard ones.
    pub extra: Vec<(String, String)>,
}

/// A streaming RPC-III writer: one group of every channel buffered; the last frame padded
/// with each channel's last value (and `SAMPLES` saying where the data ends).
pub struct Writer<W: Write> {
    w: W,
    spec: Spec,
    group: Vec<f64>,
    filled: usize,
    pushed: u64,
    bytes: Vec<u8>,
    at: u64,
}

/// The parameters a writer's header holds for `spec`, FORMAT, NUM_HEADER_BLOCKS and
/// NUM_PARAMS first.
fn header_params(spec: &Spec) -> Result<Vec<(String, String)>, Rpc3Error> {
    let n = spec.channels.len();
    let frames = spec.samples.div_ceil(WRITE_PTS as u64);
    let mut p: Vec<(String, String)> = vec![
        ("FILE_TYPE".into(), "TIME_HISTORY".into()),
        ("TIME_TYPE".into(), spec.time_type.into()),
        ("DATA_TYPE".into(), spec.data_type.key().into()),
        ("DELTA_T".into(), num_text(spec.delta_t)),
        ("CHANNELS".into(), n.to_string()),
        ("PTS_PER_FRAME".into(), WRITE_PTS.to_string()),
        ("PTS_PER_GROUP".into(), WRITE_PTS.to_string()),
        ("FRAMES".into(), frames.to_string()),
        ("SAMPLES".into(), spec.samples.to_string()),
        ("HALF_FRAMES".into(), "0".into()),
        ("REPEATS".into(), "1".into()),
        ("BYPASS_FILTER".into(), "0".into()),
        ("INT_FULL_SCALE".into(), "32752".into()),
        ("PARTITIONS".into(), "1".into()),
        ("PART.CHAN_1".into(), "1".into()),
        ("PART.NCHAN_1".into(), n.to_string()),
    ];
    for (i, c) in spec.channels.iter().enumerate() {
        let k = i + 1;
        let scale = if spec.data_type == DataType::Int16 {
            c.scale
        } else {
            1.0
        };
        if !(scale.is_finite() && scale > 0.0) {
            return Err(Rpc3Error::Invalid(format!(
                "channel {k} `{}`: scale {scale}",
                c.name
            )));
        }
        p.push((format!("DESC.CHAN_{k}"), c.name.clone()));
        p.push((format!("UNITS.CHAN_{k}"), c.unit.clone()));
        p.push((format!("SCALE.CHAN_{k}"), num_text(scale)));
        p.push((format!("LOWER_LIMIT.CHAN_{k}"), num_text(c.limits.0)));
        p.push((format!("UPPER_LIMIT.CHAN_{k}"), num_text(c.limits.1)));
        p.push((format!("MAP.CHAN_{k}"), k.to_string()));
    }
    p.extend(spec.extra.iter().cloned());
    let nparams = p.len() + 3;
    let blocks = nparams.div_ceil(4);
    if blocks as u64 > MAX_HEADER_BLOCKS {
        return Err(Rpc3Error::Invalid(format!(
            "{n} channels: too many for one header"
        )));
    }
    let mut all = vec![
        ("FORMAT".to_string(), "BINARY_IEEE_LITTLE_END".to_string()),
        ("NUM_HEADER_BLOCKS".into(), blocks.to_string()),
        ("NUM_PARAMS".into(), nparams.to_string()),
    ];
    all.extend(p);
    Ok(all)
}

/// The header blocks of parameters `all`: each key ASCII, each value Latin-1 (as readers
/// decode the header: `N·m` and `°` fit, control characters do not), within its field.
fn header_blocks(all: &[(String, String)]) -> Result<Vec<u8>, Rpc3Error> {
    let blocks = all.len().div_ceil(4);
    let mut head = vec![0u8; blocks * BLOCK];
    for (i, (k, v)) in all.iter().enumerate() {
        // Latin-1, as readers decode the header: `N·m` and `°` fit, control characters do not.
        let latin1 = |s: &str| -> Option<Vec<u8>> {
            s.chars()
                .map(|c| {
                    u8::try_from(u32::from(c))
                        .ok()
                        .filter(|&b| b >= 0x20 && b != 0x7F)
                })
                .collect()
        };
        let (Some(kb), Some(vb)) = (
            latin1(k).filter(|b| b.len() <= KEY && b.is_ascii()),
            latin1(v),
        ) else {
            return Err(Rpc3Error::Invalid(format!(
                "parameter `{k}` = `{v}`: keys are ASCII, values Latin-1 text"
            )));
        };
        if vb.len() > PARAM - KEY {
            return Err(Rpc3Error::Invalid(format!(
                "parameter `{k}` = `{v}`: a value is at most 96 characters"
            )));
        }
        head[i * PARAM..i * PARAM + kb.len()].copy_from_slice(&kb);
        head[i * PARAM + KEY..i * PARAM + KEY + vb.len()].copy_from_slice(&vb);
    }
    Ok(head)
}

impl<W: Write> Writer<W> {
    /// Writes the header of `spec`.
    pub fn new(mut w: W, spec: Spec) -> Result<Self, Rpc3Error> {
        if spec.channels.is_empty() || spec.samples == 0 {
            return Err(Rpc3Error::Invalid(
                "no channels or no samples to write".into(),
            ));
        }
        if !(spec.delta_t > 0.0 && spec.delta_t.is_finite()) {
            return Err(Rpc3Error::Invalid(format!("DELTA_T {} s", spec.delta_t)));
        }
        let n = spec.channels.len();
        let head = header_blocks(&header_params(&spec)?)?;
        w.write_all(&head)
            .map_err(|cause| Rpc3Error::Io { offset: 0, cause })?;
        Ok(Self {
            w,
            group: vec![0.0; n * WRITE_PTS],
            filled: 0,
            pushed: 0,
            bytes: Vec::with_capacity(n * WRITE_PTS * 4),
            at: head.len() as u64,
            spec,
        })
    }

    /// Appends one sample of every channel.
    pub fn push(&mut self, row: &[f64]) -> Result<(), Rpc3Error> {
        let n = self.spec.channels.len();
        if row.len() != n {
            return Err(Rpc3Error::Invalid(format!(
                "a sample of {} values for {n} channels",
                row.len()
            )));
        }
        if self.pushed >= self.spec.samples {
            return Err(Rpc3Error::Invalid(format!(
                "more than the {} samples declared",
                self.spec.samples
            )));
        }
        let ppg = WRITE_PTS;
        for (c, &v) in row.iter().enumerate() {
            self.group[c * ppg + self.filled] = v;
        }
        self.filled += 1;
        self.pushed += 1;
        if self.filled == ppg {
            self.flush_group()?;
        }
        Ok(())
    }

    fn flush_group(&mut self) -> Result<(), Rpc3Error> {
        let ppg = WRITE_PTS;
        self.bytes.clear();
        for (c, ch) in self.spec.channels.iter().enumerate() {
            let vals = &mut self.group[c * ppg..(c + 1) * ppg];
            // Pad a short last group with the channel's last value.
            if self.filled < ppg && self.filled > 0 {
                let last = vals[self.filled - 1];
                vals[self.filled..].fill(last);
            }
            for (i, &v) in vals.iter().enumerate() {
                match self.spec.data_type {
                    DataType::Float32 => {
                        #[allow(clippy::cast_possible_truncation)]
                        let f = v as f32;
                        self.bytes.extend_from_slice(&f.to_le_bytes());
                    }
                    DataType::Int16 => {
                        let q = (v / ch.scale).round();
                        if !q.is_finite() {
                            return Err(Rpc3Error::Invalid(format!(
                                "channel `{}` sample {}: {v} is not a number int16 can hold",
                                ch.name,
                                self.pushed - self.filled as u64 + i as u64
                            )));
                        }
                        // Clamped to the full scale first: the cast cannot wrap.
                        #[allow(clippy::cast_possible_truncation)]
                        let q = q.clamp(-INT_FULL_SCALE, INT_FULL_SCALE) as i16;
                        self.bytes.extend_from_slice(&q.to_le_bytes());
                    }
                }
            }
        }
        self.w
            .write_all(&self.bytes)
            .map_err(|cause| Rpc3Error::Io {
                offset: self.at,
                cause,
            })?;
        self.at += self.bytes.len() as u64;
        self.filled = 0;
        Ok(())
    }

    /// Writes the last (padded) group; every declared sample must have been pushed.
    pub fn finish(mut self) -> Result<W, Rpc3Error> {
        if self.pushed != self.spec.samples {
            return Err(Rpc3Error::Invalid(format!(
                "{} samples written of the {} declared",
                self.pushed, self.spec.samples
            )));
        }
        if self.filled > 0 {
            self.flush_group()?;
        }
        self.w.flush().map_err(|cause| Rpc3Error::Io {
            offset: self.at,
            cause,
        })?;
        Ok(self.w)
    }
}

#[cfg(test)]
#[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
mod tests {
    use super::*;
    use std::io::Cursor;

    fn spec(dt: DataType, samples: u64) -> Spec {
        Spec {
            delta_t: 0.001,
            data_type: dt,
            time_type: "RESPONSE",
            channels: vec![
                Channel {
                    name: "out:z.fz_n".into(),
                    unit: "N".into(),
                    scale: int16_scale(2000.0),
                    limits: (-2000.0, 2000.0),
                },
                Channel {
                    name: "out:z.z_mm".into(),
                    unit: "N·m".into(),
                    scale: int16_scale(5.0),
                    limits: (-5.0, 5.0),
                },
            ],
            samples,
            extra: vec![("OPERATION".into(), "leafhil test".into())],
        }
    }

    fn write(dt: DataType, n: u64) -> (Vec<u8>, Vec<[f64; 2]>) {
        let rows: Vec<[f64; 2]> = (0..n)
            .map(|i| {
                let t = i as f64 * 1e-3;
                [2000.0 * (7.0 * t).sin(), 5.0 * (3.0 * t).cos()]
            })
            .collect();
        let mut w = Writer::new(Vec::new(), spec(dt, n)).unwrap();
        for r in &rows {
            w.push(r).unwrap();
        }
        (w.finish().unwrap(), rows)
    }

    fn read_back(bytes: &[u8]) -> Result<(Header, Vec<Vec<f64>>), Rpc3Error> {
        let mut c = Cursor::new(bytes);
        let h = read_header(&mut c)?;
        h.check_len(bytes.len() as u64)?;
        let mut out = Vec::new();
        read_data(&mut c, &h, &[0, 1], |_, v| out.push(v.to_vec()))?;
        Ok((h, out))
    }

    #[test]
    fn float_and_int16_read_back_within_their_resolution() {
        for (dt, n) in [
            (DataType::Float32, 2500),
            (DataType::Int16, 1024),
            (DataType::Int16, 1),
        ] {
            let (bytes, rows) = write(dt, n);
            let (h, back) = read_back(&bytes).unwrap();
            assert_eq!(h.samples, n);
            assert_eq!(h.channels[1].unit, "N·m");
            assert_eq!(back.len(), rows.len());
            for (r, b) in rows.iter().zip(&back) {
                for c in 0..2 {
                    let tol = match dt {
                        DataType::Float32 => 0.0,
                        DataType::Int16 => h.channels[c].scale * 0.5,
                    };
                    let expect = if dt == DataType::Float32 {
                        f64::from(r[c] as f32)
                    } else {
                        r[c]
                    };
                    assert!((b[c] - expect).abs() <= tol, "{} vs {}", b[c], r[c]);
                }
            }
        }
    }

    fn set_param(bytes: &mut [u8], key: &str, value: &str) {
        for i in 0..bytes.len() / PARAM {
            if field_text(&bytes[i * PARAM..i * PARAM + KEY]) == key {
                let v = &mut bytes[i * PARAM + KEY..(i + 1) * PARAM];
                v.fill(0);
                v[..value.len()].copy_from_slice(value.as_bytes());
                return;
            }
        }
        panic!("no {key}");
    }

    #[test]
    fn a_header_that_lies_is_refused_with_its_offset() {
        let (good, _) = write(DataType::Int16, 3000);
        let e = |f: &dyn Fn(&mut Vec<u8>)| {
            let mut b = good.clone();
            f(&mut b);
            read_back(&b)
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default()
        };
        assert!(e(&|b| b[0] = b'X').starts_with("byte 0: not an RPC-III file"));
        assert!(e(&|b| set_param(b, "CHANNELS", "3")).contains("no `DESC.CHAN_3`"));
        let more = e(&|b| set_param(b, "FRAMES", "4"));
        assert!(
            more.contains("truncated: the header's 2 channels × 4 frames"),
            "{more}"
        );
        let fewer = e(&|b| {
            set_param(b, "FRAMES", "2");
            set_param(b, "SAMPLES", "2048");
        });
        assert!(
            fewer.contains("past the data the header describes"),
            "{fewer}"
        );
        assert!(e(&|b| b.truncate(1000)).contains("truncated"));
        assert!(
            e(&|b| set_param(b, "DELTA_T", "nan")).contains("DELTA_T `nan` is not a finite number")
        );
        assert!(e(&|b| set_param(b, "NUM_PARAMS", "99999")).starts_with("byte 288: NUM_PARAMS"));
        assert!(e(&|b| set_param(b, "FORMAT", "BINARY_IEEE_BIG_END")).contains("not supported"));
        assert!(e(&|b| set_param(b, "PTS_PER_GROUP", "1000")).contains("not a multiple"));
        assert!(e(&|b| set_param(b, "SAMPLES", "999999")).contains("SAMPLES `999999`"));
        assert!(e(&|b| set_param(b, "DATA_TYPE", "DOUBLE")).contains("DATA_TYPE `DOUBLE`"));
    }

    #[test]
    fn numbers_in_the_header_always_read_as_floats() {
        assert_eq!(num_text(1.0), "1.0");
        assert_eq!(num_text(0.001), "0.001");
        assert_eq!(num_text(f64::NAN), "0.0");
        let tiny = num_text(1e-300);
        assert!(
            tiny.len() <= 96 && tiny.parse::<f64>().unwrap() == 1e-300,
            "{tiny}"
        );
    }
}
