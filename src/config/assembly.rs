//! `kind = "assembly"`: parts from their own config files (or inline text) into one
//! [`Assembly`], and the self-contained text a record stores for it.

use std::path::{Path, PathBuf};

use super::{Built, ConfigError, ModelFile, ModelKind, PartConfig, Source, from_toml, read_text};
use crate::model::assembly::Assembly;

/// Where a part's config text comes from, for messages: its file, or the assembly's own
/// file and the part's key.
fn part_text(src: &Source, i: usize, p: &PartConfig) -> Result<(PathBuf, String), ConfigError> {
    let key = format!("part[{i}]");
    match (&p.config, &p.text) {
        (Some(c), None) => {
            let path = src.path.parent().unwrap_or(Path::new(".")).join(c);
            Ok((path.clone(), read_text(&path)?))
        }
        (None, Some(t)) => Ok((
            PathBuf::from(format!("{}#{key}", src.path.display())),
            t.clone(),
        )),
        (Some(_), Some(_)) => Err(src.err(
            &format!("{key}.text"),
            "(text)",
            "give the part's `config` file or its `text`, not both",
        )),
        (None, None) => Err(src.err(
            &key,
            &p.name,
            "a part needs `config` (its model config file) or `text`",
        )),
    }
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
    if parts.len() > crate::model::assembly::MAX_PARTS {
        return Err(src.err(
            "part",
            parts.len(),
            format!("at most {} parts", crate::model::assembly::MAX_PARTS),
        ));
    }
    let step_ns = (dt * 1e9).round() as u64;
    let mut models = Vec::with_capacity(parts.len());
    for (i, p) in parts.iter().enumerate() {
        let (path, text) = part_text(src, i, p)?;
        let model = super::parse_nested(&path, &text, true)?.into_model();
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
        models.push((p.name.clone(), model));
    }
    let a = Assembly::new(models).map_err(|e| src.err("part", "(parts)", e.to_string()))?;
    Ok(Built::Assembly(Box::new(a)))
}

/// The model config text a record stores: the file itself, or for an assembly the same
/// assembly with every part's file inlined as `text`, so that the record verifies on its own.
pub fn record_text(path: &Path) -> Result<String, ConfigError> {
    let text = read_text(path)?;
    let file: ModelFile = from_toml(path, &text)?;
    if file.kind != ModelKind::Assembly {
        return Ok(text);
    }
    let mut doc: toml::Table = from_toml(path, &text)?;
    let src = Source { path, text: &text };
    // The parts as the schema already read them, beside their tables in the document.
    let parts = file.part.unwrap_or_default();
    if let Some(toml::Value::Array(list)) = doc.get_mut("part") {
        for (i, (v, part)) in list.iter_mut().zip(&parts).enumerate() {
            let Some(t) = v.as_table_mut() else { continue };
            let (_, body) = part_text(&src, i, part)?;
            t.remove("config");
            t.insert("text".into(), toml::Value::String(body));
        }
    }
    let out = toml::to_string(&doc).map_err(|e| ConfigError {
        file: path.to_path_buf(),
        line: None,
        key: None,
        value: None,
        reason: format!("cannot write the assembly out for the record: {e}"),
    })?;
    Ok(format!(
        "# {} with its parts inlined (what the record was made from)\n{out}",
        path.display()
    ))
}
