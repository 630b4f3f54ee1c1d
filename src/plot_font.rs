//! The plots' text font: found once per process and registered with plotters.
//! (Apart from `tools` so that the fuzz crate, which compiles `tools.rs`, needs no plotters.)

/// Where the plots' font (DejaVu Sans) is looked for after `MPCFORMER_FONT`.
const FONT_CANDIDATES: [&str; 3] =
    ["/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf", "/usr/share/fonts/dejavu/DejaVuSans.ttf", "/usr/share/fonts/TTF/DejaVuSans.ttf"];

/// Registers the plots' text font with plotters as "sans-serif", once per process:
/// `MPCFORMER_FONT`, else DejaVu Sans where Debian-like systems keep it. `Err`: the places looked.
pub fn register_plot_font() -> Result<(), String> {
    static FONT: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    FONT.get_or_init(|| {
        let env = std::env::var("MPCFORMER_FONT").ok();
        let candidates: Vec<String> = env.iter().cloned().chain(FONT_CANDIDATES.iter().map(|s| s.to_string())).collect();
        for c in &candidates {
            if let Ok(bytes) = std::fs::read(c) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", plotters::style::FontStyle::Normal, bytes).is_ok() {
                    return Ok(());
                }
            }
        }
        Err(candidates.join(", "))
    })
    .clone()
}
