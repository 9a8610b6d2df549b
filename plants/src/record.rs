//! Run recordings: a preallocated table of named columns, written as CSV.
//!
//! Column names say what a value is: `t_s`, `cmd:<input>` (commanded), `u:<input>`
//! (applied, after faults and saturation), `y:<output>` (measured), `x:<state>` (true),
//! `d:<channel>`, `fault:input:<input>` (true effective input fault u − u_cmd, the book's
//! composite fault), `fault:channel:<name>`, `fault:sensor:<output>` (y − y_true − noise),
//! `param:<name>`, `on_stop`, and `ctrl:<signal>` for what the controller exposes
//! (estimates). Truth (`x:`, `fault:`) is recorded beside the measurements and never given
//! to the controller.

use std::io::Write;
use std::path::Path;

/// A table of f64 rows with named columns.
#[derive(Clone, Debug, Default)]
pub struct Recording {
    columns: Vec<String>,
    data: Vec<f64>,
}

impl Recording {
    /// An empty recording with room for `rows` rows.
    pub fn with_capacity(columns: Vec<String>, rows: usize) -> Self {
        let n = columns.len();
        Recording {
            columns,
            data: Vec::with_capacity(rows * n),
        }
    }

    /// Column names.
    pub fn columns(&self) -> &[String] {
        &self.columns
    }

    /// Number of rows.
    pub fn rows(&self) -> usize {
        if self.columns.is_empty() {
            0
        } else {
            self.data.len() / self.columns.len()
        }
    }

    /// Append a row (must have one value per column). Does not allocate while within the
    /// capacity given at construction.
    #[inline]
    pub fn push_row(&mut self, row: &[f64]) {
        debug_assert_eq!(row.len(), self.columns.len());
        self.data.extend_from_slice(row);
    }

    /// Index of a column.
    pub fn column_index(&self, name: &str) -> Option<usize> {
        self.columns.iter().position(|c| c == name)
    }

    /// A column's values.
    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let j = self.column_index(name)?;
        let n = self.columns.len();
        Some(self.data.iter().skip(j).step_by(n).copied().collect())
    }

    /// Row `i`.
    pub fn row(&self, i: usize) -> &[f64] {
        let n = self.columns.len();
        &self.data[i * n..(i + 1) * n]
    }

    /// Write as CSV (header line, then one line per row, shortest round-trip floats).
    pub fn write_csv(&self, w: &mut impl Write) -> std::io::Result<()> {
        writeln!(w, "{}", self.columns.join(","))?;
        let mut line = String::with_capacity(self.columns.len() * 12);
        for i in 0..self.rows() {
            line.clear();
            for (j, v) in self.row(i).iter().enumerate() {
                if j > 0 {
                    line.push(',');
                }
                use std::fmt::Write as _;
                let _ = write!(line, "{v}");
            }
            line.push('\n');
            w.write_all(line.as_bytes())?;
        }
        w.flush()
    }

    /// Write a CSV file (via a temporary file renamed into place, so a reader never sees a
    /// half-written file).
    pub fn save_csv(&self, path: &Path) -> std::io::Result<()> {
        let tmp = path.with_extension("csv.partial");
        {
            let f = std::fs::File::create(&tmp)?;
            let mut w = std::io::BufWriter::new(f);
            self.write_csv(&mut w)?;
            w.into_inner().map_err(|e| e.into_error())?.sync_all()?;
        }
        std::fs::rename(&tmp, path)
    }

    /// Read a CSV written by [`Recording::write_csv`].
    pub fn read_csv(text: &str) -> Result<Recording, String> {
        let mut lines = text.lines();
        let header = lines.next().ok_or("empty CSV")?;
        let columns: Vec<String> = header.split(',').map(str::to_string).collect();
        let mut data = Vec::new();
        for (i, l) in lines.enumerate() {
            let vals: Result<Vec<f64>, _> = l.split(',').map(str::parse::<f64>).collect();
            let vals = vals.map_err(|e| format!("line {}: {e}", i + 2))?;
            if vals.len() != columns.len() {
                return Err(format!(
                    "line {}: {} values for {} columns",
                    i + 2,
                    vals.len(),
                    columns.len()
                ));
            }
            data.extend(vals);
        }
        Ok(Recording { columns, data })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_round_trip_is_exact() {
        let mut r = Recording::with_capacity(vec!["t_s".into(), "x:a".into()], 3);
        r.push_row(&[0.0, 0.1]);
        r.push_row(&[0.001, 1.0 / 3.0]);
        r.push_row(&[0.002, -1e-300]);
        let mut buf = Vec::new();
        r.write_csv(&mut buf).unwrap();
        let back = Recording::read_csv(std::str::from_utf8(&buf).unwrap()).unwrap();
        assert_eq!(back.columns(), r.columns());
        assert_eq!(back.column("x:a").unwrap(), vec![0.1, 1.0 / 3.0, -1e-300]);
    }
}
