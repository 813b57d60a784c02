//! Shared pieces of the PNG charts (loss curve, sweep seeds): the error of a failed drawing and
//! the PNG encoding of a plotters RGB buffer.

use std::path::Path;

use super::ReportError;

/// A plotters or encoder failure while drawing the chart at `path`.
pub fn plot_err(path: &Path, e: impl std::fmt::Display) -> ReportError {
    ReportError::Plot {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// The PNG of a `w` × `h` RGB buffer (`path` names the chart in errors).
///
/// # Errors
/// [`ReportError::Plot`] when the buffer has the wrong size or encoding fails.
pub fn encode_rgb_png(buf: Vec<u8>, w: u32, h: u32, path: &Path) -> Result<Vec<u8>, ReportError> {
    let mut png = Vec::new();
    image::RgbImage::from_raw(w, h, buf)
        .ok_or_else(|| plot_err(path, "pixel buffer has the wrong size"))?
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|e| plot_err(path, e))?;
    Ok(png)
}
