//! `kind = "assembly"`: parts from their own config files (or inline text) into one
//! [`Assembly`], and the self-contained text a record stores for it.

use std::path::{Path, PathBuf};

use super::{
    Built, ConfigError, Files, ModelFile, ModelKind, PartConfig, Source, from_toml, read_text,
};
use crate::assembly::Assembly;

fn part_text(src: &Source, i: usize, p: &PartConfig) -> Result<(PathBuf, String), ConfigError> {
    super::nested_text(
        src,
        &format!("part[{i}]"),
        p.config.as_ref(),
        p.text.as_ref(),
    )
}

pub(super) fn build_assembly(
    src: &Source,
    parts: &[PartConfig],
    dt: f64,
) -> Result<Built, ConfigError> {
    if parts.is_empty() {
        return Err(src.err(
            "part",
            "(missing)",
            "kind = \"assembly\" needs [[part]] entries (name, config)",
        ));
    }
    if parts.len() > crate::assembly::MAX_PARTS {
        return Err(src.err(
            "part",
            parts.len(),
            format!("at most {} parts", crate::assembly::MAX_PARTS),
        ));
    }
    let mut models = Vec::with_capacity(parts.len());
    for (name, built) in build_parts(src, parts, dt)? {
        models.push((name, built.into_model()));
    }
    let a = Assembly::new(models).map_err(|e| src.err("part", "(parts)", e.to_string()))?;
    Ok(Built::Assembly(Box::new(a)))
}

/// Each part built on its own, after the same checks as in an assembly.
pub(super) fn build_parts(
    src: &Source,
    parts: &[PartConfig],
    dt: f64,
) -> Result<Vec<(String, Built)>, ConfigError> {
    let step_ns = crate::num::saturating_u64((dt * 1e9).round());
    let mut built = Vec::with_capacity(parts.len());
    for (i, p) in parts.iter().enumerate() {
        let (path, text) = part_text(src, i, p)?;
        let b = super::parse_nested(src.files, &path, &text, true, src.defaults)?;
        let model: &dyn crate::Model = match &b {
            Built::Spring { model, .. } => model.as_ref(),
            Built::Bogie(m) => m.as_ref(),
            Built::Assembly(m) => m.as_ref(),
            Built::Compensated(m) => m.as_ref(),
        };
        if model.step_ns() != step_ns {
            return Err(src.err(
                &format!("part[{i}].config"),
                path.display(),
                format!(
                    "the part steps every {} µs, the assembly every {} µs: set the same \
                     `step_us` in both",
                    model.step_ns() / 1000,
                    step_ns / 1000
                ),
            ));
        }
        built.push((p.name.clone(), b));
    }
    Ok(built)
}

/// The model config text a record stores: the file itself, or — for an assembly, or a bogie
/// whose equalizer leaf is a spring file — the same config with every file it names inlined
/// as `text`, so that the record verifies on its own.
pub fn record_text(files: &dyn Files, path: &Path) -> Result<String, ConfigError> {
    let text = read_text(files, path)?;
    inline(files, path, &text)
}

fn inline(files: &dyn Files, path: &Path, text: &str) -> Result<String, ConfigError> {
    let file: ModelFile = from_toml(path, text)?;
    let src = Source {
        path,
        text,
        files,
        defaults: super::Defaults::default(),
    };
    let mut doc: toml::Table = from_toml(path, text)?;
    match file.kind {
        ModelKind::Spring => return Ok(text.to_string()),
        ModelKind::Bogie => {
            let Some(eq) = file.bogie.as_ref().and_then(|b| b.equalizer.as_ref()) else {
                return Ok(text.to_string());
            };
            if eq.config.is_none() {
                return Ok(text.to_string());
            }
            let key = "bogie.equalizer";
            let (_, body) = super::nested_text(&src, key, eq.config.as_ref(), eq.text.as_ref())?;
            if let Some(t) = doc
                .get_mut("bogie")
                .and_then(|b| b.get_mut("equalizer"))
                .and_then(|e| e.as_table_mut())
            {
                t.remove("config");
                t.insert("text".into(), toml::Value::String(body));
            }
        }
        ModelKind::Assembly => {
            // The parts as the schema already read them, beside their tables in the document.
            let parts = file.part.unwrap_or_default();
            if let Some(toml::Value::Array(list)) = doc.get_mut("part") {
                for (i, (v, part)) in list.iter_mut().zip(&parts).enumerate() {
                    let Some(t) = v.as_table_mut() else { continue };
                    let (part_path, body) = part_text(&src, i, part)?;
                    let body = inline(files, &part_path, &body)?;
                    t.remove("config");
                    t.insert("text".into(), toml::Value::String(body));
                }
            }
        }
    }
    let out = toml::to_string(&doc).map_err(|e| ConfigError {
        file: path.to_path_buf(),
        line: None,
        key: None,
        value: None,
        reason: format!("cannot write the config out for the record: {e}"),
    })?;
    Ok(format!(
        "# {} with the files it names inlined (what the record was made from)\n{out}",
        path.display()
    ))
}
