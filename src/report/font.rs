//! The one font every plot uses: DejaVu Sans, compiled into the binary (the `dejavu` crate) and
//! registered with plotters' ab_glyph text backend, so drawing text never looks for system font
//! packages (fontconfig) and works on a bare machine.

use std::sync::OnceLock;

/// The family name plots ask for.
pub const FAMILY: &str = "sans-serif";

/// Registers DejaVu Sans (regular and bold) under [`FAMILY`] once per process. Returns false when
/// the embedded font could not be parsed, which would be a build defect, not a user error.
pub fn ensure_registered() -> bool {
    static DONE: OnceLock<bool> = OnceLock::new();
    *DONE.get_or_init(|| {
        use plotters::style::FontStyle;
        let regular =
            plotters::style::register_font(FAMILY, FontStyle::Normal, dejavu::sans::regular());
        let bold = plotters::style::register_font(FAMILY, FontStyle::Bold, dejavu::sans::bold());
        regular.is_ok() && bold.is_ok()
    })
}
