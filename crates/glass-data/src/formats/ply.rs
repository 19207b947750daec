//! PLY point clouds: ASCII, binary little endian and binary big endian, with `x y z` vertex
//! properties of type float or double. Other vertex properties (normals, colours ...) and other
//! elements (faces ...) are parsed and skipped, so the element counts in the header are checked
//! against the data: a count that does not match is an error, not a silent misread.

use std::path::Path;

use crate::error::{DataError, Result};

/// The storage format of a PLY body.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlyFormat {
    Ascii,
    BinaryLittleEndian,
    BinaryBigEndian,
}

/// A scalar PLY type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(name: &str) -> Option<Self> {
        Some(match name {
            "char" | "int8" => Self::I8,
            "uchar" | "uint8" => Self::U8,
            "short" | "int16" => Self::I16,
            "ushort" | "uint16" => Self::U16,
            "int" | "int32" => Self::I32,
            "uint" | "uint32" => Self::U32,
            "float" | "float32" => Self::F32,
            "double" | "float64" => Self::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }

    /// Decodes one binary value.
    fn decode(self, bytes: &[u8], big_endian: bool) -> f64 {
        let mut b = [0u8; 8];
        b[..self.size()].copy_from_slice(&bytes[..self.size()]);
        if big_endian {
            b[..self.size()].reverse();
        }
        match self {
            Self::I8 => f64::from(b[0] as i8),
            Self::U8 => f64::from(b[0]),
            Self::I16 => f64::from(i16::from_le_bytes([b[0], b[1]])),
            Self::U16 => f64::from(u16::from_le_bytes([b[0], b[1]])),
            Self::I32 => f64::from(i32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            Self::U32 => f64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            Self::F32 => f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            Self::F64 => f64::from_le_bytes(b),
        }
    }
}

/// A property: a scalar, or a list with its count type and item type.
#[derive(Debug, Clone, PartialEq)]
enum Property {
    Scalar {
        name: String,
        ty: Scalar,
    },
    List {
        name: String,
        count: Scalar,
        item: Scalar,
    },
}

#[derive(Debug, Clone, PartialEq)]
struct Element {
    name: String,
    count: usize,
    properties: Vec<Property>,
}

#[derive(Debug, Clone, PartialEq)]
struct Header {
    format: PlyFormat,
    elements: Vec<Element>,
    /// Byte offset of the body.
    body_start: usize,
}

/// Reads the vertices of a PLY file as points (m). Errors name the file and the problem.
pub fn read_ply(path: impl AsRef<Path>) -> Result<Vec<[f32; 3]>> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|source| DataError::Io {
        path: path.to_owned(),
        source,
    })?;
    parse_ply(&bytes).map_err(|reason| DataError::Format {
        path: path.to_owned(),
        reason: format!("PLY: {reason}"),
    })
}

/// Parses PLY bytes into the vertex positions.
pub fn parse_ply(bytes: &[u8]) -> std::result::Result<Vec<[f32; 3]>, String> {
    let header = parse_header(bytes)?;
    let (vertex_index, xyz) = vertex_layout(&header)?;
    let body = &bytes[header.body_start..];
    let points = match header.format {
        PlyFormat::Ascii => read_ascii_body(body, &header, vertex_index, xyz)?,
        PlyFormat::BinaryLittleEndian => read_binary_body(body, &header, vertex_index, xyz, false)?,
        PlyFormat::BinaryBigEndian => read_binary_body(body, &header, vertex_index, xyz, true)?,
    };
    check_points(&points)?;
    Ok(points)
}

fn parse_header(bytes: &[u8]) -> std::result::Result<Header, String> {
    const END: &[u8] = b"end_header";
    let end = bytes
        .windows(END.len())
        .position(|w| w == END)
        .ok_or("no 'end_header' line: not a PLY file or a truncated header")?;
    // The body starts after the end_header line's newline (LF or CRLF).
    let mut body_start = end + END.len();
    if bytes.get(body_start) == Some(&b'\r') {
        body_start += 1;
    }
    if bytes.get(body_start) == Some(&b'\n') {
        body_start += 1;
    }
    let text = std::str::from_utf8(&bytes[..end]).map_err(|_| "the header is not text")?;
    let mut lines = text.lines().map(str::trim);
    if lines.next() != Some("ply") {
        return Err("the file does not start with 'ply'".into());
    }
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    for (n, line) in lines.enumerate() {
        let words: Vec<&str> = line.split_whitespace().collect();
        let line_no = n + 2;
        match words.as_slice() {
            [] | ["comment", ..] | ["obj_info", ..] => {}
            ["format", name, _version] => {
                format = Some(match *name {
                    "ascii" => PlyFormat::Ascii,
                    "binary_little_endian" => PlyFormat::BinaryLittleEndian,
                    "binary_big_endian" => PlyFormat::BinaryBigEndian,
                    other => {
                        return Err(format!("header line {line_no}: unknown format '{other}'"))
                    }
                })
            }
            ["element", name, count] => elements.push(Element {
                name: (*name).to_owned(),
                count: count.parse().map_err(|_| {
                    format!("header line {line_no}: element count '{count}' is not a number")
                })?,
                properties: Vec::new(),
            }),
            ["property", rest @ ..] => {
                let element = elements.last_mut().ok_or_else(|| {
                    format!("header line {line_no}: a property before any element")
                })?;
                element.properties.push(parse_property(rest, line_no)?);
            }
            _ => return Err(format!("header line {line_no}: cannot parse '{line}'")),
        }
    }
    let format = format.ok_or("the header has no 'format' line")?;
    Ok(Header {
        format,
        elements,
        body_start,
    })
}

fn parse_property(words: &[&str], line_no: usize) -> std::result::Result<Property, String> {
    let ty = |name: &str| {
        Scalar::parse(name)
            .ok_or_else(|| format!("header line {line_no}: unknown property type '{name}'"))
    };
    match words {
        ["list", count, item, name] => Ok(Property::List {
            name: (*name).to_owned(),
            count: ty(count)?,
            item: ty(item)?,
        }),
        [t, name] => Ok(Property::Scalar {
            name: (*name).to_owned(),
            ty: ty(t)?,
        }),
        _ => Err(format!(
            "header line {line_no}: cannot parse property '{}'",
            words.join(" ")
        )),
    }
}

/// The index of the vertex element and the property positions of x, y, z in it.
fn vertex_layout(header: &Header) -> std::result::Result<(usize, [usize; 3]), String> {
    let vertex_index = header
        .elements
        .iter()
        .position(|e| e.name == "vertex")
        .ok_or("no 'element vertex' in the header")?;
    let vertex = &header.elements[vertex_index];
    let mut xyz = [usize::MAX; 3];
    for (slot, axis) in xyz.iter_mut().zip(["x", "y", "z"]) {
        let position = vertex
            .properties
            .iter()
            .position(|p| matches!(p, Property::Scalar { name, .. } if name == axis))
            .ok_or_else(|| format!("the vertex element has no '{axis}' property"))?;
        if let Property::Scalar { ty, .. } = &vertex.properties[position] {
            if !matches!(ty, Scalar::F32 | Scalar::F64) {
                return Err(format!(
                    "vertex property '{axis}' is {ty:?}; only float and double coordinates are read"
                ));
            }
        }
        *slot = position;
    }
    Ok((vertex_index, xyz))
}

fn read_ascii_body(
    body: &[u8],
    header: &Header,
    vertex_index: usize,
    xyz: [usize; 3],
) -> std::result::Result<Vec<[f32; 3]>, String> {
    let text = std::str::from_utf8(body).map_err(|_| "the ASCII body is not text")?;
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let mut points = Vec::new();
    for (e, element) in header.elements.iter().enumerate() {
        if e == vertex_index {
            // Every row is at least one line: never reserve more rows than the body has bytes.
            points.reserve(element.count.min(body.len()));
        }
        for row in 0..element.count {
            let (_, line) = lines.next().ok_or_else(|| {
                format!(
                    "the data ends after {row} of the {} '{}' rows the header declares",
                    element.count, element.name
                )
            })?;
            let values = parse_ascii_row(line, element)
                .map_err(|r| format!("'{}' row {row}: {r}", element.name))?;
            if e == vertex_index {
                points.push(xyz.map(|i| values[i] as f32));
            }
        }
    }
    if let Some((n, _)) = lines.next() {
        return Err(format!(
            "more data than the header declares (line {} of the body is left over): \
             the element counts are wrong",
            n + 1
        ));
    }
    Ok(points)
}

/// The scalar values of one ASCII row (list properties give no value).
fn parse_ascii_row(line: &str, element: &Element) -> std::result::Result<Vec<f64>, String> {
    let mut tokens = line.split_whitespace();
    let mut next = |what: &str| -> std::result::Result<f64, String> {
        let t = tokens
            .next()
            .ok_or_else(|| format!("too few values (missing {what})"))?;
        t.parse::<f64>()
            .map_err(|_| format!("'{t}' is not a number ({what})"))
    };
    let mut values = Vec::with_capacity(element.properties.len());
    for p in &element.properties {
        match p {
            Property::Scalar { name, .. } => values.push(next(name)?),
            Property::List { name, .. } => {
                let n = next(name)?;
                if !(n >= 0.0 && n.fract() == 0.0) {
                    return Err(format!("list length {n} of '{name}' is not a count"));
                }
                for _ in 0..n as usize {
                    next(name)?;
                }
                values.push(f64::NAN);
            }
        }
    }
    if tokens.next().is_some() {
        return Err(format!(
            "more values than the {} properties",
            element.properties.len()
        ));
    }
    Ok(values)
}

fn read_binary_body(
    body: &[u8],
    header: &Header,
    vertex_index: usize,
    xyz: [usize; 3],
    big_endian: bool,
) -> std::result::Result<Vec<[f32; 3]>, String> {
    let mut pos = 0usize;
    let mut points = Vec::new();
    for (e, element) in header.elements.iter().enumerate() {
        let truncated = |row: usize| {
            format!(
                "the data ends inside '{}' row {row} of the {} the header declares (truncated \
                 file or wrong count)",
                element.name, element.count
            )
        };
        // The smallest row (lists empty) must fit `count` times in what is left of the body:
        // a huge declared count is an error here, not a long loop or a huge allocation.
        let min_row: usize = element
            .properties
            .iter()
            .map(|p| match p {
                Property::Scalar { ty, .. } => ty.size(),
                Property::List { count, .. } => count.size(),
            })
            .sum();
        let left = body.len() - pos;
        if min_row == 0 {
            // An element without properties has no bytes: its rows hold nothing to read.
            continue;
        }
        if element.count > left / min_row {
            return Err(truncated(left / min_row));
        }
        if e == vertex_index {
            points.reserve(element.count);
        }
        for row in 0..element.count {
            let mut coords = [0f32; 3];
            for (p, property) in element.properties.iter().enumerate() {
                match property {
                    Property::Scalar { ty, .. } => {
                        let bytes = body
                            .get(pos..pos + ty.size())
                            .ok_or_else(|| truncated(row))?;
                        if e == vertex_index {
                            if let Some(axis) = xyz.iter().position(|&i| i == p) {
                                coords[axis] = ty.decode(bytes, big_endian) as f32;
                            }
                        }
                        pos += ty.size();
                    }
                    Property::List { count, item, .. } => {
                        let bytes = body
                            .get(pos..pos + count.size())
                            .ok_or_else(|| truncated(row))?;
                        let n = count.decode(bytes, big_endian);
                        if !(n >= 0.0 && n.fract() == 0.0) {
                            return Err(format!(
                                "list length {n} in '{}' is not a count",
                                element.name
                            ));
                        }
                        // A float count type can declare any length: bound it by the bytes.
                        let end = (n as usize)
                            .checked_mul(item.size())
                            .and_then(|b| b.checked_add(pos + count.size()))
                            .filter(|&end| end <= body.len())
                            .ok_or_else(|| truncated(row))?;
                        pos = end;
                    }
                }
            }
            if e == vertex_index {
                points.push(coords);
            }
        }
    }
    if pos != body.len() {
        return Err(format!(
            "{} bytes left after the last element: the element counts in the header do not \
             match the data",
            body.len() - pos
        ));
    }
    Ok(points)
}

fn check_points(points: &[[f32; 3]]) -> std::result::Result<(), String> {
    if points.is_empty() {
        return Err("the cloud has no vertices".into());
    }
    if let Some(i) = points.iter().position(|p| p.iter().any(|c| !c.is_finite())) {
        return Err(format!("vertex {i} is not finite: {:?}", points[i]));
    }
    Ok(())
}

/// Encodes points as a binary little-endian PLY with float x y z.
pub fn to_binary_le(points: &[[f32; 3]]) -> Vec<u8> {
    let mut out = format!(
        "ply\nformat binary_little_endian 1.0\ncomment written by glass\nelement vertex {}\n\
         property float x\nproperty float y\nproperty float z\nend_header\n",
        points.len()
    )
    .into_bytes();
    for p in points {
        for c in p {
            out.extend_from_slice(&c.to_le_bytes());
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(format: &str, count: usize, props: &str) -> Vec<u8> {
        format!("ply\r\nformat {format} 1.0\r\ncomment test\r\nelement vertex {count}\r\n{props}end_header\r\n")
            .into_bytes()
    }

    #[test]
    fn reads_ascii_with_extra_properties_and_faces() {
        let text = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
                    property float z\nproperty uchar red\nproperty list uchar int tags\n\
                    element face 1\nproperty list uchar int vertex_indices\nend_header\n\
                    1 2 3 255 0\n4 5 6e-1 0 2 7 8\n-1 -2 -3 9 1 1\n3 0 1 2\n";
        let points = parse_ply(text.as_bytes()).unwrap();
        assert_eq!(
            points,
            vec![[1.0, 2.0, 3.0], [4.0, 5.0, 0.6], [-1.0, -2.0, -3.0]]
        );
    }

    #[test]
    fn reads_binary_both_endians_float_and_double() {
        let mut le = header(
            "binary_little_endian",
            2,
            "property double x\nproperty double y\nproperty double z\nproperty uchar alpha\n",
        );
        let mut be = header(
            "binary_big_endian",
            2,
            "property float x\nproperty float y\nproperty float z\n",
        );
        for p in [[0.5f64, -1.0, 2.25], [3.0, 4.0, 5.0]] {
            for c in p {
                le.extend_from_slice(&c.to_le_bytes());
                be.extend_from_slice(&(c as f32).to_be_bytes());
            }
            le.push(7);
        }
        let want = vec![[0.5, -1.0, 2.25], [3.0, 4.0, 5.0]];
        assert_eq!(parse_ply(&le).unwrap(), want);
        assert_eq!(parse_ply(&be).unwrap(), want);
    }

    #[test]
    fn wrong_vertex_count_is_an_error_both_ways() {
        let points = [[1.0f32, 2.0, 3.0], [4.0, 5.0, 6.0]];
        let good = to_binary_le(&points);
        assert_eq!(parse_ply(&good).unwrap(), points.to_vec());
        // The same body under a header that declares a different vertex count.
        let swap = |count: &str| {
            let mut b = Vec::new();
            let h = String::from_utf8_lossy(&good[..good.len() - 24])
                .replace("element vertex 2", &format!("element vertex {count}"));
            b.extend_from_slice(h.as_bytes());
            b.extend_from_slice(&good[good.len() - 24..]);
            b
        };
        let msg = parse_ply(&swap("3")).unwrap_err();
        assert!(msg.contains("ends inside 'vertex' row 2 of the 3"), "{msg}");
        let msg = parse_ply(&swap("1")).unwrap_err();
        assert!(msg.contains("12 bytes left"), "{msg}");
        let ascii = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n4 5 6\n";
        let msg = parse_ply(ascii.as_bytes()).unwrap_err();
        assert!(msg.contains("after 2 of the 3 'vertex' rows"), "{msg}");
        let ascii = ascii.replace("vertex 3", "vertex 1");
        let msg = parse_ply(ascii.as_bytes()).unwrap_err();
        assert!(msg.contains("more data than the header declares"), "{msg}");
    }

    #[test]
    fn rejects_bad_headers_and_values() {
        let cases: [(&[u8], &str); 6] = [
            (b"plx\nformat ascii 1.0\nend_header\n", "does not start with 'ply'"),
            (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n", "no 'end_header'"),
            (
                b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n",
                "no 'z' property",
            ),
            (
                b"ply\nformat ascii 1.0\nelement vertex 1\nproperty int x\nproperty int y\nproperty int z\nend_header\n1 2 3\n",
                "only float and double",
            ),
            (
                b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 abc\n",
                "'abc' is not a number",
            ),
            (
                b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 nan 3\n",
                "not finite",
            ),
        ];
        for (bytes, want) in cases {
            let msg = parse_ply(bytes).unwrap_err();
            assert!(msg.contains(want), "{msg} (wanted {want})");
        }
    }

    const XYZ: &str = "property float x\nproperty float y\nproperty float z\n";

    #[test]
    fn huge_binary_vertex_count_is_an_error_before_any_allocation() {
        let bytes = header("binary_little_endian", 1 << 60, XYZ);
        let msg = parse_ply(&bytes).unwrap_err();
        assert!(
            msg.contains("ends inside 'vertex' row 0 of the 1152921504606846976"),
            "{msg}"
        );
    }

    #[test]
    fn huge_ascii_vertex_count_reserves_no_more_than_the_body() {
        // Used to reserve 2^60 points up front: "capacity overflow".
        let mut bytes = header("ascii", 1 << 60, XYZ);
        bytes.extend_from_slice(b"1 2 3\n");
        let msg = parse_ply(&bytes).unwrap_err();
        assert!(msg.contains("data ends after 1"), "{msg}");
    }

    #[test]
    fn element_without_properties_and_huge_count_does_not_loop() {
        // A property-less element has no bytes: 2^62 empty rows used to be iterated one by one.
        let mut bytes = format!(
            "ply\nformat binary_little_endian 1.0\nelement vertex 1\n{XYZ}element empty {}\n\
             end_header\n",
            1u64 << 62
        )
        .into_bytes();
        for c in [1.0f32, 2.0, 3.0] {
            bytes.extend_from_slice(&c.to_le_bytes());
        }
        assert_eq!(parse_ply(&bytes).unwrap(), vec![[1.0, 2.0, 3.0]]);
    }

    #[test]
    fn float_list_count_is_bounded_by_the_data() {
        // A float count type can say 1e30 items: `n as usize * size` used to overflow.
        let mut bytes = header(
            "binary_little_endian",
            1,
            &format!("{XYZ}property list float double extra\n"),
        );
        for c in [1.0f32, 2.0, 3.0, 1e30] {
            bytes.extend_from_slice(&c.to_le_bytes());
        }
        let msg = parse_ply(&bytes).unwrap_err();
        assert!(msg.contains("truncated"), "{msg}");
        let mut bytes = header(
            "binary_little_endian",
            1,
            &format!("{XYZ}property list float double extra\n"),
        );
        for c in [1.0f32, 2.0, 3.0, 0.5] {
            bytes.extend_from_slice(&c.to_le_bytes());
        }
        let msg = parse_ply(&bytes).unwrap_err();
        assert!(msg.contains("not a count"), "{msg}");
    }
}
