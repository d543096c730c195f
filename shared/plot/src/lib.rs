//! What every refsense picture (`whistle-inference plot`, `pose-inference plot`) needs: the
//! embedded font, one error type for plotters' drawing errors, and the PNG writer.

use std::path::Path;
use std::sync::Once;

use plotters::style::FontStyle;

/// The font family every label is drawn with; [`register_font`] makes it the embedded font.
pub const FAMILY: &str = "sans-serif";

/// DejaVu Sans from Debian's fonts-dejavu-core (licence beside it in shared/assets/fonts),
/// embedded so a machine needs no system fonts.
static FONT: &[u8] = include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../assets/fonts/DejaVuSans.ttf"
));

/// Registers the embedded font as [`FAMILY`]; call before drawing text (cheap after the first).
pub fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        if plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).is_err() {
            panic!("the embedded DejaVuSans.ttf is a valid TrueType font");
        }
    });
}

/// A plotters drawing call failed (its errors are generic over the backend).
#[derive(Debug, thiserror::Error)]
#[error("drawing the picture: {0}")]
pub struct DrawError(String);

/// For `.map_err(draw_err)?` on any plotters call.
pub fn draw_err<E: std::fmt::Display>(e: E) -> DrawError {
    DrawError(e.to_string())
}

/// Writing the PNG failed; the message names the file.
#[derive(Debug, thiserror::Error)]
#[error("{path}: cannot write the PNG")]
pub struct SaveError {
    path: String,
    #[source]
    source: image::ImageError,
}

/// Writes an RGB8 buffer of `width` x `height` to `out` as PNG.
pub fn save_png(out: &Path, rgb: &[u8], width: u32, height: u32) -> Result<(), SaveError> {
    image::save_buffer_with_format(
        out,
        rgb,
        width,
        height,
        image::ExtendedColorType::Rgb8,
        image::ImageFormat::Png,
    )
    .map_err(|source| SaveError {
        path: out.display().to_string(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use plotters::prelude::*;

    #[test]
    fn text_in_the_embedded_font_draws_pixels_and_the_png_reads_back() {
        register_font();
        let (w, h) = (120u32, 40u32);
        let mut buf = vec![255u8; (w * h * 3) as usize];
        {
            let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
            root.draw(&Text::new("Ag", (5, 5), (FAMILY, 24).into_font()))
                .map_err(draw_err)
                .unwrap();
            root.present().map_err(draw_err).unwrap();
        }
        assert!(buf.iter().any(|&v| v < 128), "no text pixels");
        let dir = tempfile::tempdir().unwrap();
        let png = dir.path().join("text.png");
        save_png(&png, &buf, w, h).unwrap();
        assert_eq!(image::open(&png).unwrap().to_rgb8().into_raw(), buf);
    }

    #[test]
    fn a_png_that_cannot_be_written_names_the_file() {
        let e = save_png(Path::new("/nonexistent/dir/x.png"), &[0; 3], 1, 1).unwrap_err();
        assert_eq!(
            e.to_string(),
            "/nonexistent/dir/x.png: cannot write the PNG"
        );
    }
}

/// The checks both services' `plot` and `detect` command tests make (feature `testing`, for
/// dev-dependencies only).
#[cfg(feature = "testing")]
pub mod testing {
    use std::path::Path;
    use std::process::{Command, Output};

    /// Runs `exe plot FILE -o OUT` and checks it refused `file` cleanly: a non-zero exit, no
    /// panic, stderr naming the file and `what`, and no picture written.
    pub fn assert_plot_refuses(exe: &str, file: &Path, what: &str) {
        let dir = tempfile::tempdir().unwrap();
        let png = dir.path().join("out.png");
        let out = Command::new(exe)
            .arg("plot")
            .arg(file)
            .arg("-o")
            .arg(&png)
            .output()
            .unwrap();
        let stderr = String::from_utf8(out.stderr).unwrap();
        assert!(
            !out.status.success(),
            "{}: exit must be non-zero",
            file.display()
        );
        assert!(
            stderr.contains(&file.display().to_string()) && stderr.contains(what),
            "{what}: {stderr}"
        );
        assert!(!stderr.contains("panicked"), "{stderr}");
        assert!(!png.exists(), "no picture for a bad file");
    }

    /// Checks the output of `detect` with stdout piped: a success, exactly one JSON line per
    /// file (in order, its `file` field the file), and no progress-bar bytes (carriage returns,
    /// escapes, the bar's `unit` count) on either stream.
    pub fn assert_json_lines_without_progress(out: &Output, files: &[String], unit: &str) {
        assert!(out.status.success());
        let stdout = String::from_utf8(out.stdout.clone()).unwrap();
        let stderr = String::from_utf8(out.stderr.clone()).unwrap();
        let lines: Vec<&str> = stdout.lines().collect();
        assert_eq!(lines.len(), files.len(), "{stdout}");
        for (line, file) in lines.iter().zip(files) {
            let v: serde_json::Value = serde_json::from_str(line).unwrap();
            assert_eq!(v["file"], file.as_str());
        }
        assert_eq!(
            stdout.len(),
            lines.iter().map(|l| l.len() + 1).sum::<usize>()
        );
        let bar = format!("{unit},");
        for (name, s) in [("stdout", &stdout), ("stderr", &stderr)] {
            assert!(
                !s.contains('\r') && !s.contains('\u{1b}') && !s.contains(&bar),
                "progress bytes on {name}: {s:?}"
            );
        }
    }
}
