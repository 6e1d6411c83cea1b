//! `leafhil fmu CONFIG [-o FILE.fmu] [--fmi 3|2] [--lib LIBRARY]`: a co-simulation FMU of any
//! model config — `modelDescription.xml` from `leafhil_fmu::describe`, the shared library
//! (`libleafhil_fmu.so`, built with the workspace) under `binaries/`, the config with every
//! file it names inlined under `resources/model.toml`.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::{Args, ValueEnum};

use leafhil_fmu::Version;
use leafhil_model::config::NoFiles;

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum FmiArg {
    /// FMI 3.0.
    #[value(name = "3")]
    V3,
    /// FMI 2.0 (what most rig and vehicle tools load today).
    #[value(name = "2")]
    V2,
}

#[derive(Debug, Args)]
pub struct FmuArgs {
    /// A model config: a spring, a bogie or an assembly (the truck).
    pub config: PathBuf,
    /// The FMU to write (default: the config's name, `.fmu`, in the current folder).
    #[arg(long, short = 'o')]
    pub out: Option<PathBuf>,
    /// The FMI version.
    #[arg(long, value_enum, default_value = "3")]
    pub fmi: FmiArg,
    /// The FMU's shared library (default: `libleafhil_fmu.so` beside this program, where
    /// `cargo build` puts it).
    #[arg(long)]
    pub lib: Option<PathBuf>,
}

/// `leafhil_<stem>`, with every character a C identifier cannot hold as `_`.
fn model_identifier(config: &Path) -> String {
    let stem = config
        .file_stem()
        .map_or("model".into(), |s| s.to_string_lossy().to_string());
    let s: String = stem
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    format!("leafhil_{s}")
}

/// The library beside this executable (or in its `deps/`, where a test build leaves it).
fn default_lib() -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("where is this program")?;
    let dir = exe.parent().unwrap_or(Path::new("."));
    for p in [
        dir.join("libleafhil_fmu.so"),
        dir.join("deps/libleafhil_fmu.so"),
    ] {
        if p.is_file() {
            return Ok(p);
        }
    }
    bail!(
        "{}: no libleafhil_fmu.so here: build it with `cargo build --release` (the workspace) \
         or `cargo build --release -p leafhil-fmu`, or name it with --lib",
        dir.display()
    )
}

pub fn run(a: FmuArgs) -> anyhow::Result<()> {
    let text = leafhil::config::record_text(&a.config)?;
    // The FMU's resources must stand alone: build the model from the inlined text with no
    // file access, as the FMU will.
    let model = leafhil_model::config::parse(&NoFiles, &a.config, &text)?.into_model();
    let version = match a.fmi {
        FmiArg::V3 => Version::Fmi3,
        FmiArg::V2 => Version::Fmi2,
    };
    let id = model_identifier(&a.config);
    let token = leafhil_fmu::token(&text);
    let xml = leafhil_fmu::describe(
        model.as_ref(),
        version,
        &id,
        &token,
        &format!(
            "leafhil model {} ({} inputs, {} outputs, step {} ns)",
            a.config.display(),
            model.inputs().len(),
            model.outputs().len(),
            model.step_ns()
        ),
    );
    let lib = match a.lib {
        Some(l) => l,
        None => default_lib()?,
    };
    let so = std::fs::read(&lib).with_context(|| format!("reading {}", lib.display()))?;
    let out = a
        .out
        .unwrap_or_else(|| PathBuf::from(format!("{}.fmu", id.trim_start_matches("leafhil_"))));
    let part = out.with_extension("fmu.part");
    let write = || -> anyhow::Result<()> {
        let f =
            std::fs::File::create(&part).with_context(|| format!("creating {}", part.display()))?;
        let mut z = zip::ZipWriter::new(f);
        let opt = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Deflated);
        z.start_file("modelDescription.xml", opt)?;
        z.write_all(xml.as_bytes())?;
        z.start_file(
            format!("binaries/{}/{id}.so", version.platform_dir()),
            opt.unix_permissions(0o755),
        )?;
        z.write_all(&so)?;
        z.start_file("resources/model.toml", opt)?;
        z.write_all(text.as_bytes())?;
        z.finish()?.sync_all()?;
        Ok(())
    };
    if let Err(e) = write() {
        let _ = std::fs::remove_file(&part);
        return Err(e);
    }
    std::fs::rename(&part, &out).with_context(|| format!("writing {}", out.display()))?;
    println!(
        "{}: FMI {} co-simulation, model {id}: {} inputs, {} outputs, {} parameters, step {} s",
        out.display(),
        match version {
            Version::Fmi3 => "3.0",
            Version::Fmi2 => "2.0",
        },
        model.inputs().len(),
        model.outputs().len(),
        model.tunables().len(),
        model.step_ns() as f64 * 1e-9
    );
    Ok(())
}
