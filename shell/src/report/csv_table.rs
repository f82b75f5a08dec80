//! A CSV file with a header, read into named numeric columns (what `progress.csv`, `eval.csv`
//! and `model.csv` hold). Empty cells and non-numbers read as NaN.

use std::path::Path;

use super::ReportError;

#[derive(Clone, Debug, PartialEq)]
pub struct Table {
    pub header: Vec<String>,
    pub rows: Vec<Vec<f64>>,
}

impl Table {
    pub fn read(path: &Path) -> Result<Self, ReportError> {
        let text = std::fs::read_to_string(path).map_err(|source| ReportError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    pub fn parse(text: &str, name: &str) -> Result<Self, ReportError> {
        let mut lines = text.lines().filter(|l| !l.trim().is_empty());
        let header: Vec<String> = lines
            .next()
            .ok_or_else(|| ReportError::Format {
                path: name.into(),
                what: "empty file".into(),
            })?
            .split(',')
            .map(|s| s.trim().to_string())
            .collect();
        let mut rows = Vec::new();
        for (i, line) in lines.enumerate() {
            let row: Vec<f64> = line
                .split(',')
                .map(|c| c.trim().parse().unwrap_or(f64::NAN))
                .collect();
            if row.len() != header.len() {
                return Err(ReportError::Format {
                    path: name.into(),
                    what: format!(
                        "row {} has {} cells, the header has {}",
                        i + 1,
                        row.len(),
                        header.len()
                    ),
                });
            }
            rows.push(row);
        }
        Ok(Self { header, rows })
    }

    pub fn index(&self, column: &str) -> Option<usize> {
        self.header.iter().position(|h| h == column)
    }

    /// The values of `column`, or `None` when the file has no such column.
    pub fn column(&self, column: &str) -> Option<Vec<f64>> {
        let i = self.index(column)?;
        Some(self.rows.iter().map(|r| r[i]).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn columns_by_name() {
        let t = Table::parse("step,eval/return\n1000,5.5\n2000,\n", "x").unwrap();
        assert_eq!(t.column("step").unwrap(), vec![1000.0, 2000.0]);
        assert!(t.column("eval/return").unwrap()[1].is_nan());
        assert!(t.column("nope").is_none());
        let e = Table::parse("a,b\n1\n", "x.csv").unwrap_err();
        assert_eq!(e.to_string(), "x.csv: row 1 has 1 cells, the header has 2");
    }
}
