//! Configuration errors that name the file, the key path and, where the TOML source lets
//! us find it, the line and column.
//!
//! Parsing is two-step (ARCHITECTURE.md §3.6): serde errors (unknown keys, wrong types)
//! come with a byte span from the TOML parser; validation errors come with a key path,
//! which [`locate`] resolves to a span by walking the spanned document.

use std::fmt;
use std::path::{Path, PathBuf};

/// A configuration error.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file was read but its content is wrong.
    #[error("{}", Invalid::fmt_line(.0))]
    Invalid(Invalid),
}

/// Where and what in a configuration file.
#[derive(Debug, Clone, PartialEq)]
pub struct Invalid {
    /// The file (or `<inline>` for text without a file).
    pub file: PathBuf,
    /// Dotted key path with array indices, e.g. `fault[2].end_s` (empty for the whole file).
    pub key: String,
    /// 1-based line, if known.
    pub line: Option<usize>,
    /// 1-based column, if known.
    pub column: Option<usize>,
    /// What is wrong.
    pub message: String,
}

impl Invalid {
    fn fmt_line(&self) -> String {
        let mut s = self.file.display().to_string();
        if let Some(l) = self.line {
            s.push_str(&format!(":{l}"));
            if let Some(c) = self.column {
                s.push_str(&format!(":{c}"));
            }
        }
        if !self.key.is_empty() {
            s.push_str(&format!(": {}", self.key));
        }
        s.push_str(&format!(": {}", self.message));
        s
    }
}

impl ConfigError {
    /// An error at `key` of `file`, located in `source` if possible.
    pub fn at(file: &Path, source: &str, key: &str, message: impl fmt::Display) -> ConfigError {
        let (line, column) = match locate(source, key) {
            Some(off) => {
                let (l, c) = line_col(source, off);
                (Some(l), Some(c))
            }
            None => (None, None),
        };
        ConfigError::Invalid(Invalid {
            file: file.to_path_buf(),
            key: key.to_string(),
            line,
            column,
            message: message.to_string(),
        })
    }

    /// Convert a TOML deserialisation error, finding the key path from its span.
    pub fn from_toml(file: &Path, source: &str, e: &toml::de::Error) -> ConfigError {
        let span = e.span();
        let key = span
            .as_ref()
            .and_then(|s| key_at(source, s.start))
            .unwrap_or_default();
        let (line, column) = match &span {
            Some(s) => {
                let (l, c) = line_col(source, s.start);
                (Some(l), Some(c))
            }
            None => (None, None),
        };
        ConfigError::Invalid(Invalid {
            file: file.to_path_buf(),
            key,
            line,
            column,
            message: e.message().trim().to_string(),
        })
    }

    /// The structured error, if this is a content error.
    pub fn invalid(&self) -> Option<&Invalid> {
        match self {
            ConfigError::Invalid(i) => Some(i),
            ConfigError::Io { .. } => None,
        }
    }
}

/// 1-based line and column of byte offset `off`.
pub fn line_col(source: &str, off: usize) -> (usize, usize) {
    let off = off.min(source.len());
    let before = &source[..off];
    let line = before.matches('\n').count() + 1;
    let col = before.rfind('\n').map(|p| off - p).unwrap_or(off + 1);
    (line, col)
}

enum Seg<'a> {
    Key(&'a str),
    Index(usize),
}

fn segments(path: &str) -> Vec<Seg<'_>> {
    let mut out = Vec::new();
    for part in path.split('.') {
        let mut rest = part;
        if let Some(b) = rest.find('[') {
            if b > 0 {
                out.push(Seg::Key(&rest[..b]));
            }
            rest = &rest[b..];
            while let Some(stripped) = rest.strip_prefix('[') {
                let Some(e) = stripped.find(']') else { break };
                if let Ok(i) = stripped[..e].parse() {
                    out.push(Seg::Index(i));
                }
                rest = &stripped[e + 1..];
            }
        } else if !rest.is_empty() {
            out.push(Seg::Key(rest));
        }
    }
    out
}

/// Byte offset of the value (or the deepest existing parent) at `key_path` in `source`.
pub fn locate(source: &str, key_path: &str) -> Option<usize> {
    use toml::de::{DeTable, DeValue};
    let doc = DeTable::parse(source).ok()?;
    let mut best: Option<usize> = None;
    let mut cur: Option<&toml::Spanned<DeValue<'_>>> = None;
    let mut table: Option<&DeTable<'_>> = Some(doc.get_ref());
    for seg in segments(key_path) {
        match seg {
            Seg::Key(k) => {
                let t = table?;
                let (kspan, v) = match t.iter().find(|(name, _)| name.get_ref().as_ref() == k) {
                    Some((name, v)) => (name.span(), v),
                    None => return best,
                };
                best = Some(kspan.start);
                cur = Some(v);
            }
            Seg::Index(i) => {
                let arr = match cur.map(|v| v.get_ref()) {
                    Some(DeValue::Array(a)) => a,
                    _ => return best,
                };
                let Some(v) = arr.get(i) else { return best };
                best = Some(v.span().start);
                cur = Some(v);
            }
        }
        table = match cur.map(|v| v.get_ref()) {
            Some(DeValue::Table(t)) => Some(t),
            _ => None,
        };
    }
    best
}

/// The key path of the innermost value (or key) whose span contains `offset`.
pub fn key_at(source: &str, offset: usize) -> Option<String> {
    use toml::de::{DeTable, DeValue};
    // Standard-table headers do not give their table value a span that covers the body,
    // so collect every (path, span) and take the narrowest one containing `offset`.
    fn collect(v: &DeValue<'_>, path: &str, out: &mut Vec<(String, std::ops::Range<usize>)>) {
        match v {
            DeValue::Table(t) => {
                for (k, val) in t.iter() {
                    let p = if path.is_empty() {
                        k.get_ref().to_string()
                    } else {
                        format!("{path}.{}", k.get_ref())
                    };
                    out.push((p.clone(), k.span()));
                    out.push((p.clone(), val.span()));
                    collect(val.get_ref(), &p, out);
                }
            }
            DeValue::Array(a) => {
                for (i, val) in a.iter().enumerate() {
                    let p = format!("{path}[{i}]");
                    out.push((p.clone(), val.span()));
                    collect(val.get_ref(), &p, out);
                }
            }
            _ => {}
        }
    }
    let doc = DeTable::parse(source).ok()?;
    let mut all = Vec::new();
    collect(&DeValue::Table(doc.get_ref().clone()), "", &mut all);
    all.into_iter()
        .filter(|(_, s)| s.start <= offset && offset < s.end.max(s.start + 1))
        .min_by_key(|(_, s)| s.end - s.start)
        .map(|(p, _)| p)
}

#[cfg(test)]
mod tests {
    use super::*;

    const SRC: &str =
        "duration_s = 10\n\n[[fault]]\nkind = \"a\"\n\n[[fault]]\nkind = \"b\"\nend_s = 3\n";

    #[test]
    fn locates_array_of_tables_entries() {
        let off = locate(SRC, "fault[1].end_s").unwrap();
        assert_eq!(line_col(SRC, off).0, 8);
        let off = locate(SRC, "fault[1].start_s").unwrap(); // missing: the parent table
        assert_eq!(line_col(SRC, off).0, 6); // the `[[fault]]` header of that entry
        assert_eq!(line_col(SRC, locate(SRC, "duration_s").unwrap()), (1, 1));
    }

    #[test]
    fn display_has_file_line_key() {
        let e = ConfigError::at(
            Path::new("x.toml"),
            SRC,
            "fault[1].end_s",
            "ends before it starts",
        );
        assert_eq!(
            e.to_string(),
            "x.toml:8:1: fault[1].end_s: ends before it starts"
        );
    }

    #[test]
    fn key_at_finds_nested_key() {
        let src = "a = 1\n[b]\nc = { d = 2, e = [1, 2] }\n";
        let off = src.find("2, e").unwrap();
        assert_eq!(key_at(src, off).unwrap(), "b.c.d");
    }
}
