//! XYZ text point clouds: one point per line, `x y z` first, any further columns (colours,
//! normals) ignored. Numbers are separated by whitespace or commas; blank lines and lines
//! starting with `#` or `//` are skipped.

use std::path::Path;

use crate::error::{DataError, Result};

/// Reads an XYZ text file as points (m); errors name the file and the line.
pub fn read_xyz(path: impl AsRef<Path>) -> Result<Vec<[f32; 3]>> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|source| DataError::Io {
        path: path.to_owned(),
        source,
    })?;
    parse_xyz(&text).map_err(|reason| DataError::Format {
        path: path.to_owned(),
        reason: format!("XYZ: {reason}"),
    })
}

/// Parses XYZ text.
pub fn parse_xyz(text: &str) -> std::result::Result<Vec<[f32; 3]>, String> {
    let mut points = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') || line.starts_with("//") {
            continue;
        }
        let mut tokens = line
            .split(|c: char| c.is_whitespace() || c == ',')
            .filter(|t| !t.is_empty());
        let mut point = [0f32; 3];
        for (axis, slot) in ["x", "y", "z"].iter().zip(point.iter_mut()) {
            let token = tokens
                .next()
                .ok_or_else(|| format!("line {}: no {axis} value in '{line}'", n + 1))?;
            let value: f32 = token
                .parse()
                .map_err(|_| format!("line {}: '{token}' is not a number", n + 1))?;
            if !value.is_finite() {
                return Err(format!("line {}: {axis} = {token} is not finite", n + 1));
            }
            *slot = value;
        }
        points.push(point);
    }
    if points.is_empty() {
        return Err("the file holds no points".into());
    }
    Ok(points)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_whitespace_commas_comments_and_extra_columns() {
        let text = "# x y z r g b\n1 2 3 255 0 0\r\n\n4.5,\t-6e-1, 7\n// note\n  8 9 10\n";
        let points = parse_xyz(text).unwrap();
        assert_eq!(
            points,
            vec![[1.0, 2.0, 3.0], [4.5, -0.6, 7.0], [8.0, 9.0, 10.0]]
        );
    }

    #[test]
    fn bad_number_names_the_line() {
        let msg = parse_xyz("1 2 3\n4 x5 6\n").unwrap_err();
        assert!(msg.contains("line 2") && msg.contains("'x5'"), "{msg}");
        let msg = parse_xyz("1 2\n").unwrap_err();
        assert!(msg.contains("line 1: no z"), "{msg}");
        assert!(parse_xyz("# only a comment\n")
            .unwrap_err()
            .contains("no points"));
        assert!(parse_xyz("1 inf 2").unwrap_err().contains("not finite"));
    }
}
