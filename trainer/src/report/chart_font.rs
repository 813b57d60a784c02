//! [`ChartFont`]: the TrueType font the charts draw their text with, found on the system at run
//! time (momad ships no font). Plotters' `ab_glyph` backend needs the font bytes for the whole
//! process, so the file is read and registered once, on first use, and kept.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::style::FontStyle;

/// Environment variable naming a TTF file to use instead of the system search.
pub const FONT_ENV: &str = "MOMAD_FONT";

/// Family name the found font is registered under.
pub const FONT_FAMILY: &str = "momad-sans";

/// Where fonts are looked for, in order (Debian/Ubuntu, Arch, Fedora, macOS).
pub const FONT_CANDIDATES: [&str; 8] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu-sans-fonts/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/liberation-sans/LiberationSans-Regular.ttf",
    "/System/Library/Fonts/Supplemental/Arial.ttf",
    "/Library/Fonts/Arial.ttf",
];

/// A registered chart font.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChartFont {
    /// The file it was read from.
    pub path: PathBuf,
}

static REGISTERED: OnceLock<Option<ChartFont>> = OnceLock::new();

impl ChartFont {
    /// The process's chart font: `$MOMAD_FONT` if set, else the first of [`FONT_CANDIDATES`]
    /// that exists and parses; `None` when there is none (charts are then drawn without text).
    pub fn system() -> Option<&'static ChartFont> {
        REGISTERED
            .get_or_init(|| {
                let env = std::env::var_os(FONT_ENV).map(PathBuf::from);
                env.into_iter()
                    .chain(FONT_CANDIDATES.iter().map(PathBuf::from))
                    .find_map(|p| register(&p))
            })
            .as_ref()
    }
}

/// Reads and registers `path`; the bytes are leaked on purpose (plotters keeps a `'static`
/// reference), which happens at most once per process.
fn register(path: &Path) -> Option<ChartFont> {
    let bytes = std::fs::read(path).ok()?;
    let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
    plotters::style::register_font(FONT_FAMILY, FontStyle::Normal, bytes).ok()?;
    Some(ChartFont {
        path: path.to_path_buf(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_or_invalid_file_is_not_a_font() {
        assert_eq!(register(Path::new("/nonexistent/font.ttf")), None);
        let tmp = std::env::temp_dir().join(format!("momad-not-a-font-{}.ttf", std::process::id()));
        std::fs::write(&tmp, b"not a font").unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(register(&tmp), None);
        let _ = std::fs::remove_file(&tmp);
    }
}
