//! RPC-III drive and response files (`.drv`, `.rsp`, `.tim`, `.rpc`) as traces: each channel
//! mapped to one of the model's command ports — by a channel map, or by its name — scaled
//! into the port's unit and resampled to the loop's tick like a CSV trace (linear
//! interpolation from the file's `DELTA_T`). The bytes are [`leafhil_formats::rpc3`]'s; this
//! module owns the mapping.
//!
//! A channel map is a small TOML file:
//!
//! ```toml
//! [[channel]]
//! rpc = 3              # the file's channel number (from 1), or
//! # name = "VERT_DISP" # its DESC.CHAN_n
//! port = "z.z_mm"      # a command port of the model
//! unit = "m"           # optional: the unit the file must say (UNITS.CHAN_n)
//! scale = 1000.0       # port value = scale × file value + offset (default 1 and 0)
//! offset = 0.0
//! ```

use std::io::BufReader;
use std::path::Path;

use leafhil_formats::rpc3;
use serde::Deserialize;

use super::loadcase::MAX_DURATION_S;
use super::trace::{CsvTrace, TraceError};
use crate::can::map::same_unit;
use crate::config::Source;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct MapFile {
    channel: Vec<MapEntry>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct MapEntry {
    rpc: Option<i64>,
    name: Option<String>,
    port: String,
    unit: Option<String>,
    scale: Option<f64>,
    offset: Option<f64>,
}

/// One channel bound to a port.
#[derive(Debug, Clone, PartialEq)]
pub struct Bound {
    /// The file's channel, from 1.
    pub channel: usize,
    /// Its `DESC.CHAN_n`.
    pub name: String,
    /// The command port it drives.
    pub port: String,
    /// port value = scale × file value + offset.
    pub scale: f64,
    /// See `scale`.
    pub offset: f64,
}

/// What an RPC-III trace was made of, for the replay's summary.
#[derive(Debug, Clone)]
pub struct Rpc3Info {
    /// The file's channels.
    pub channels: usize,
    /// The channels that drive ports.
    pub bound: Vec<Bound>,
    /// Channels no port takes (`n`, name), by name matching only.
    pub unbound: Vec<(usize, String)>,
    /// The file's sample interval \[s\].
    pub delta_t: f64,
    /// Samples per channel.
    pub samples: u64,
}

fn binary(path: &Path, e: impl std::fmt::Display) -> TraceError {
    TraceError::Binary {
        file: path.to_path_buf(),
        reason: e.to_string(),
    }
}

/// The port a channel name means: the port's own name, or a record's column name
/// (`in:z.z_mm`).
fn port_of_name<'a>(name: &str, ports: &[(&'a str, &'a str)]) -> Option<usize> {
    let n = name.strip_prefix("in:").unwrap_or(name);
    ports.iter().position(|(p, _)| *p == n)
}

/// The bindings (port index, binding) and the channels nothing took (number, name).
type Bindings = (Vec<(usize, Bound)>, Vec<(usize, String)>);

/// Binds the header's channels to ports: by the map at `map` (its errors name line, key and
/// value), else by name.
fn bind(
    path: &Path,
    h: &rpc3::Header,
    map: Option<&Path>,
    ports: &[(&str, &str)],
) -> Result<Bindings, TraceError> {
    match map {
        None => bind_by_name(path, h, ports),
        Some(map) => bind_by_map(path, h, map, ports),
    }
}

/// Each channel bound to the port of its name (units must agree); the others unbound.
fn bind_by_name(
    path: &Path,
    h: &rpc3::Header,
    ports: &[(&str, &str)],
) -> Result<Bindings, TraceError> {
    let mut bound: Vec<(usize, Bound)> = Vec::new();
    let mut unbound = Vec::new();
    for (i, c) in h.channels.iter().enumerate() {
        let Some(p) = port_of_name(&c.name, ports) else {
            unbound.push((i + 1, c.name.clone()));
            continue;
        };
        let (pname, punit) = ports[p];
        if !c.unit.is_empty() && !same_unit(&c.unit, punit) {
            return Err(binary(
                path,
                format!(
                    "channel {} `{}` is in `{}`, the port in `{punit}`: give a channel map \
                     (--rpc-map) with `scale`",
                    i + 1,
                    c.name,
                    c.unit
                ),
            ));
        }
        if let Some((_, b)) = bound.iter().find(|(q, _)| *q == p) {
            return Err(binary(
                path,
                format!(
                    "channels {} and {} both name port `{pname}`: give a channel map (--rpc-map)",
                    b.channel,
                    i + 1
                ),
            ));
        }
        bound.push((
            p,
            Bound {
                channel: i + 1,
                name: c.name.clone(),
                port: pname.to_string(),
                scale: 1.0,
                offset: 0.0,
            },
        ));
    }
    if bound.is_empty() {
        let names: Vec<String> = h.channels.iter().map(|c| format!("`{}`", c.name)).collect();
        let known: Vec<&str> = ports.iter().map(|(n, _)| *n).collect();
        return Err(binary(
            path,
            format!(
                "no channel ({}) names a command port ({}): give a channel map (--rpc-map)",
                names.join(", "),
                known.join(", ")
            ),
        ));
    }
    Ok((bound, unbound))
}

/// Each `[[channel]]` of the channel map at `map` bound to its port.
fn bind_by_map(
    path: &Path,
    h: &rpc3::Header,
    map: &Path,
    ports: &[(&str, &str)],
) -> Result<Bindings, TraceError> {
    let mut bound: Vec<(usize, Bound)> = Vec::new();
    let text = crate::config::read_text(map)?;
    let m: MapFile = crate::config::from_toml(map, &text)?;
    let src = crate::config::source(map, &text);
    if m.channel.is_empty() {
        return Err(src
            .err("channel", "[]", "maps no channel: add [[channel]] tables")
            .into());
    }
    for (i, e) in m.channel.iter().enumerate() {
        let key = |k: &str| format!("channel[{i}].{k}");
        let ch = map_channel(&src, path, h, i, e)?;
        let b = map_binding(&src, &key, h, ch, e, ports)?;
        if let Some((_, old)) = bound.iter().find(|(q, _)| *q == b.0) {
            return Err(src
                .err(
                    &key("port"),
                    format!("\"{}\"", e.port),
                    format!("channel {} already drives this port", old.channel),
                )
                .into());
        }
        bound.push(b);
    }
    Ok((bound, Vec::new()))
}

/// The channel number (1-based) map entry `e` (the `i`-th) names, by `rpc` or by `name`.
fn map_channel(
    src: &Source,
    path: &Path,
    h: &rpc3::Header,
    i: usize,
    e: &MapEntry,
) -> Result<usize, TraceError> {
    let key = |k: &str| format!("channel[{i}].{k}");
    let ch = match (e.rpc, &e.name) {
        (Some(n), None) => usize::try_from(n)
            .ok()
            .filter(|&n| (1..=h.channels.len()).contains(&n))
            .ok_or_else(|| {
                src.err(
                    &key("rpc"),
                    n,
                    format!("{} has channels 1–{}", path.display(), h.channels.len()),
                )
            })?,
        (None, Some(name)) => {
            let hits: Vec<usize> = (0..h.channels.len())
                .filter(|&c| h.channels[c].name == *name)
                .collect();
            match hits[..] {
                [c] => c + 1,
                [] => {
                    return Err(src
                        .err(
                            &key("name"),
                            format!("\"{name}\""),
                            format!("{} has no channel of that name", path.display()),
                        )
                        .into());
                }
                _ => {
                    return Err(src
                        .err(
                            &key("name"),
                            format!("\"{name}\""),
                            format!(
                                "{} has {} channels of that name: use `rpc`",
                                path.display(),
                                hits.len()
                            ),
                        )
                        .into());
                }
            }
        }
        _ => {
            return Err(src
                .err(
                    &format!("channel[{i}]"),
                    &e.port,
                    "give exactly one of `rpc` (the channel number) and `name`",
                )
                .into());
        }
    };
    Ok(ch)
}

/// Map entry `e`'s binding of channel `ch` to its port, its unit, scale and offset checked.
fn map_binding(
    src: &Source,
    key: &dyn Fn(&str) -> String,
    h: &rpc3::Header,
    ch: usize,
    e: &MapEntry,
    ports: &[(&str, &str)],
) -> Result<(usize, Bound), TraceError> {
    let c = &h.channels[ch - 1];
    let p = ports
        .iter()
        .position(|(n, _)| *n == e.port)
        .ok_or_else(|| {
            let known: Vec<&str> = ports.iter().map(|(n, _)| *n).collect();
            src.err(
                &key("port"),
                format!("\"{}\"", e.port),
                format!("not a command port ({})", known.join(", ")),
            )
        })?;
    let punit = ports[p].1;
    if let Some(u) = &e.unit
        && !same_unit(u, &c.unit)
    {
        return Err(src
            .err(
                &key("unit"),
                format!("\"{u}\""),
                format!("channel {ch} `{}` says it is in `{}`", c.name, c.unit),
            )
            .into());
    }
    let scale = e.scale.unwrap_or(1.0);
    if !(scale.is_finite() && scale != 0.0) {
        return Err(src
            .err(&key("scale"), scale, "must be a finite number, not 0")
            .into());
    }
    let offset = e.offset.unwrap_or(0.0);
    if !offset.is_finite() {
        return Err(src.err(&key("offset"), offset, "must be finite").into());
    }
    let file_unit = e.unit.as_deref().unwrap_or(&c.unit);
    if e.scale.is_none() && !file_unit.is_empty() && !same_unit(file_unit, punit) {
        return Err(src
            .err(
                &key("port"),
                format!("\"{}\"", e.port),
                format!("channel {ch} is in `{file_unit}`, the port in `{punit}`: give `scale`"),
            )
            .into());
    }
    Ok((
        p,
        Bound {
            channel: ch,
            name: c.name.clone(),
            port: e.port.clone(),
            scale,
            offset,
        },
    ))
}

/// An RPC-III time history at `path` as a trace of the command ports `ports` (`(name,
/// unit)`), played at a tick of `dt` \[s\]; `map` is a channel map (else channels are bound
/// by name).
pub fn load_rpc3(
    path: &Path,
    map: Option<&Path>,
    ports: &[(&str, &str)],
    dt: f64,
) -> Result<(CsvTrace, Rpc3Info), TraceError> {
    let (file, len) = super::trace::open_binary(path)?;
    let mut r = BufReader::with_capacity(1 << 16, file);
    let h = rpc3::read_header(&mut r).map_err(|e| binary(path, e))?;
    h.check_len(len).map_err(|e| binary(path, e))?;
    let span = (h.samples - 1) as f64 * h.delta_t;
    if span > MAX_DURATION_S {
        return Err(binary(
            path,
            format!(
                "{} samples of {} s span {span:.0} s: at most {MAX_DURATION_S} s (24 h)",
                h.samples, h.delta_t
            ),
        ));
    }
    let (bound, unbound) = bind(path, &h, map, ports)?;
    let keep: Vec<usize> = bound.iter().map(|(_, b)| b.channel - 1).collect();
    let n = usize::try_from(h.samples).unwrap_or(usize::MAX);
    let mut cols: Vec<(usize, Vec<f64>)> = bound
        .iter()
        .map(|(p, _)| (*p, Vec::with_capacity(n)))
        .collect();
    let mut bad_value = None;
    rpc3::read_data(&mut r, &h, &keep, |k, row| {
        for ((c, b), &v) in cols.iter_mut().zip(&bound).zip(row) {
            // An offset of 0 is not added: -0 + 0 would turn a recorded -0 into +0.
            let x = if b.1.offset == 0.0 {
                b.1.scale * v
            } else {
                b.1.scale * v + b.1.offset
            };
            if !x.is_finite() && bad_value.is_none() {
                bad_value = Some((k, b.1.channel, v));
            }
            c.1.push(x);
        }
    })
    .map_err(|e| binary(path, e))?;
    if let Some((k, ch, v)) = bad_value {
        return Err(binary(
            path,
            format!("channel {ch} sample {k}: {v} is not a finite number"),
        ));
    }
    let times = (0..h.samples).map(|k| k as f64 * h.delta_t).collect();
    let info = Rpc3Info {
        channels: h.channels.len(),
        bound: bound.into_iter().map(|(_, b)| b).collect(),
        unbound,
        delta_t: h.delta_t,
        samples: h.samples,
    };
    Ok((CsvTrace::from_columns(times, cols, dt), info))
}
