//! Image, depth and pose files.

use std::path::Path;

use glass_geometry::{DepthDecoding, DepthMap, Se3};
use image::{DynamicImage, ImageReader, RgbImage};

use crate::error::{DataError, Result};

/// Opens and decodes an image file, with errors naming the file.
fn decode(path: &Path) -> Result<DynamicImage> {
    let bytes = std::fs::read(path).map_err(|source| DataError::Io {
        path: path.to_owned(),
        source,
    })?;
    decode_bytes(&bytes).map_err(|reason| DataError::Image {
        path: path.to_owned(),
        reason,
    })
}

/// Decodes an encoded image (PNG or JPEG, told apart by the content). A JPEG must end its last
/// scan with the end-of-image marker: the decoder fills a file that was cut short with grey
/// instead of failing.
fn decode_bytes(bytes: &[u8]) -> std::result::Result<DynamicImage, String> {
    if bytes.starts_with(&[0xff, 0xd8]) {
        let last_scan = bytes.windows(2).rposition(|w| w == [0xff, 0xda]);
        let end = bytes.windows(2).rposition(|w| w == [0xff, 0xd9]);
        if !matches!((last_scan, end), (Some(s), Some(e)) if e > s) {
            return Err(
                "the JPEG is cut short (no end-of-image marker after its last scan)".to_string(),
            );
        }
    }
    ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| e.to_string())?
        .decode()
        .map_err(|e| e.to_string())
}

/// Reads a colour image (PNG or JPEG) as 8-bit RGB.
pub fn read_rgb(path: impl AsRef<Path>) -> Result<RgbImage> {
    Ok(decode(path.as_ref())?.to_rgb8())
}

/// Reads a 16-bit single-channel depth PNG (7-Scenes: millimetres; 0 and 65535 invalid).
/// An 8-bit or multi-channel file is an error (it cannot hold millimetre depth), and so is a size
/// other than `expected_size` (width, height) when given.
pub fn read_depth_png(
    path: impl AsRef<Path>,
    decoding: DepthDecoding,
    expected_size: Option<(usize, usize)>,
) -> Result<DepthMap> {
    let path = path.as_ref();
    let image = decode(path)?;
    depth_from_image(image, decoding, expected_size).map_err(|reason| DataError::Format {
        path: path.to_owned(),
        reason,
    })
}

/// Decodes the bytes of a 16-bit single-channel depth PNG, as [`read_depth_png`] does a file.
pub fn parse_depth_png(
    bytes: &[u8],
    decoding: DepthDecoding,
    expected_size: Option<(usize, usize)>,
) -> std::result::Result<DepthMap, String> {
    depth_from_image(decode_bytes(bytes)?, decoding, expected_size)
}

/// The depth map of a decoded image, which must be 16-bit single-channel.
fn depth_from_image(
    image: DynamicImage,
    decoding: DepthDecoding,
    expected_size: Option<(usize, usize)>,
) -> std::result::Result<DepthMap, String> {
    let raw = match image {
        DynamicImage::ImageLuma16(raw) => raw,
        other => {
            return Err(format!(
                "depth must be a 16-bit single-channel PNG, found {:?}",
                other.color()
            ))
        }
    };
    let (width, height) = (raw.width() as usize, raw.height() as usize);
    if let Some((w, h)) = expected_size {
        if (w, h) != (width, height) {
            return Err(format!("depth is {width}x{height}, expected {w}x{h}"));
        }
    }
    DepthMap::from_u16(width, height, raw.as_raw(), decoding).map_err(|e| e.to_string())
}

/// Reads a 4x4 pose text file (7-Scenes layout) into a rigid transform, re-orthonormalised.
pub fn read_pose(path: impl AsRef<Path>) -> Result<Se3> {
    Ok(Se3::read_matrix_file(path)?)
}

/// Writes bytes atomically: to a temporary file in the same folder, then renamed over `path`.
pub fn write_atomic(path: impl AsRef<Path>, bytes: &[u8]) -> Result<()> {
    let path = path.as_ref();
    let err = |source| DataError::Write {
        path: path.to_owned(),
        source,
    };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    std::fs::create_dir_all(dir).map_err(err)?;
    let mut tmp = tempfile::NamedTempFile::new_in(dir).map_err(err)?;
    std::io::Write::write_all(&mut tmp, bytes).map_err(err)?;
    tmp.as_file().sync_all().map_err(err)?;
    // tempfile creates 0600 files; outputs are ordinary files (0644 before the umask).
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(tmp.path(), std::fs::Permissions::from_mode(0o644))
            .map_err(err)?;
    }
    tmp.persist(path).map_err(|e| err(e.error))?;
    Ok(())
}

/// Encodes an RGB image as PNG and writes it atomically.
pub fn write_png_rgb(path: impl AsRef<Path>, image: &RgbImage) -> Result<()> {
    let path = path.as_ref();
    let mut bytes = Vec::new();
    image
        .write_to(
            &mut std::io::Cursor::new(&mut bytes),
            image::ImageFormat::Png,
        )
        .map_err(|e| DataError::Image {
            path: path.to_owned(),
            reason: e.to_string(),
        })?;
    write_atomic(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{GrayImage, ImageBuffer, Luma};

    fn write_depth16(path: &Path, w: u32, h: u32, f: impl Fn(u32, u32) -> u16) {
        let img: ImageBuffer<Luma<u16>, Vec<u16>> =
            ImageBuffer::from_fn(w, h, |x, y| Luma([f(x, y)]));
        img.save(path).unwrap();
    }

    #[test]
    fn reads_16_bit_depth() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("d.png");
        write_depth16(&p, 4, 3, |x, y| {
            if x == 0 {
                0
            } else if y == 2 {
                65535
            } else {
                1000 + x as u16
            }
        });
        let d = read_depth_png(&p, DepthDecoding::default(), Some((4, 3))).unwrap();
        assert_eq!(d.get(0, 0), None);
        assert_eq!(d.get(2, 1), Some(1.002));
        assert_eq!(d.get(2, 2), None);
    }

    #[test]
    fn rejects_8_bit_depth_and_wrong_size() {
        let dir = tempfile::tempdir().unwrap();
        let p8 = dir.path().join("eight.png");
        GrayImage::from_pixel(4, 3, Luma([7])).save(&p8).unwrap();
        let msg = read_depth_png(&p8, DepthDecoding::default(), None)
            .unwrap_err()
            .to_string();
        assert!(msg.contains("eight.png") && msg.contains("16-bit"), "{msg}");
        let p16 = dir.path().join("small.png");
        write_depth16(&p16, 4, 3, |_, _| 1000);
        let msg = read_depth_png(&p16, DepthDecoding::default(), Some((640, 480)))
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("small.png") && msg.contains("4x3") && msg.contains("640x480"),
            "{msg}"
        );
    }

    #[test]
    fn truncated_png_names_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("cut.png");
        write_depth16(&p, 32, 32, |x, y| (x * y) as u16);
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
        let msg = read_depth_png(&p, DepthDecoding::default(), None)
            .unwrap_err()
            .to_string();
        assert!(msg.contains("cut.png"), "{msg}");
        let msg = read_depth_png(dir.path().join("none.png"), DepthDecoding::default(), None)
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("none.png") && msg.contains("cannot read"),
            "{msg}"
        );
    }

    #[test]
    fn atomic_write_replaces_whole_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sub/out.bin");
        write_atomic(&p, b"first").unwrap();
        write_atomic(&p, b"second").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"second");
        assert_eq!(std::fs::read_dir(p.parent().unwrap()).unwrap().count(), 1);
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(&p).unwrap().permissions().mode() & 0o777;
            assert_eq!(
                mode & 0o044,
                0o044,
                "outputs must be readable by others, mode {mode:o}"
            );
        }
    }

    #[test]
    fn parse_depth_png_decodes_bytes_like_the_file_reader() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("d.png");
        write_depth16(&p, 5, 2, |x, y| 500 * (x + y) as u16);
        let bytes = std::fs::read(&p).unwrap();
        let from_bytes = parse_depth_png(&bytes, DepthDecoding::default(), Some((5, 2))).unwrap();
        let from_file = read_depth_png(&p, DepthDecoding::default(), None).unwrap();
        assert_eq!(from_bytes.depth_m, from_file.depth_m);
        let msg = parse_depth_png(&bytes, DepthDecoding::default(), Some((4, 2))).unwrap_err();
        assert!(msg.contains("5x2") && msg.contains("4x2"), "{msg}");
        assert!(parse_depth_png(b"\x89PNG\r\n\x1a\n", DepthDecoding::default(), None).is_err());
    }
}
