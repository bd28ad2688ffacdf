//! Pixel positions a user asks the tracker to follow (`eventpoint track --points`,
//! `[tracker] points`): a CSV file of one `x,y` a line, pixels with pixel centres at
//! integers, as the daemon's keypoints. A first line of names, not numbers, is a header;
//! blank lines and lines starting with `#` are skipped.

use std::path::{Path, PathBuf};

/// Why a points file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum PointsError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        source: std::io::Error,
    },
    /// A line is not two finite numbers.
    #[error("{path}:{line}: {message}")]
    Line {
        /// The file.
        path: PathBuf,
        /// Its line number, from 1.
        line: usize,
        /// What is wrong with it.
        message: String,
    },
    /// The file holds no point.
    #[error("{path}: no point (one `x,y` a line)")]
    Empty {
        /// The file.
        path: PathBuf,
    },
}

/// The points of the CSV file at `path`, in its order.
pub fn read_points_csv(path: &Path) -> Result<Vec<[f32; 2]>, PointsError> {
    let text = std::fs::read_to_string(path).map_err(|source| PointsError::Io { path: path.into(), source })?;
    parse_points_csv(&text)
        .map_err(|(line, message)| PointsError::Line { path: path.into(), line, message })?
        .map_or_else(|| Err(PointsError::Empty { path: path.into() }), Ok)
}

/// The points of CSV `text` (`None` when it holds none), or the line number (from 1) and
/// what is wrong with it.
fn parse_points_csv(text: &str) -> Result<Option<Vec<[f32; 2]>>, (usize, String)> {
    let mut points = Vec::new();
    let mut first = true;
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let numbers: Option<Vec<f32>> =
            fields.iter().map(|f| f.parse::<f32>().ok().filter(|v| v.is_finite())).collect();
        let header = first && fields.iter().all(|f| f.parse::<f32>().is_err());
        match numbers.as_deref() {
            Some([x, y]) => points.push([*x, *y]),
            // A header names the columns.
            _ if header => {}
            _ => return Err((n + 1, format!("`{line}` is not `x,y` (two numbers, pixels)"))),
        }
        first = false;
    }
    Ok((!points.is_empty()).then_some(points))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_read_with_a_header_comments_and_blank_lines() {
        let text = "# seeds\nx,y\n10.5, 20\n\n300,4.25\n";
        assert_eq!(parse_points_csv(text), Ok(Some(vec![[10.5, 20.0], [300.0, 4.25]])));
        assert_eq!(parse_points_csv("1,2\n3;4\n"), Err((2, "`3;4` is not `x,y` (two numbers, pixels)".into())));
        assert_eq!(parse_points_csv("1,2,3\n"), Err((1, "`1,2,3` is not `x,y` (two numbers, pixels)".into())));
        assert_eq!(parse_points_csv("x,y\n"), Ok(None));
        assert_eq!(parse_points_csv("1,nan\n").unwrap_err().0, 1);
    }
}
