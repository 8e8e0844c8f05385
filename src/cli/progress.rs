//! A progress bar on stderr showing the pipeline's stage and fraction; quiet
//! when stderr is not a terminal or with --quiet.

use std::io::IsTerminal;
use std::sync::Mutex;

use indicatif::{ProgressBar, ProgressStyle};

pub struct StageBar {
    bar: Option<ProgressBar>,
    stage: Mutex<String>,
}

impl StageBar {
    pub fn new(quiet: bool) -> Self {
        let bar = (!quiet && std::io::stderr().is_terminal()).then(|| {
            let bar = ProgressBar::new(1000);
            bar.set_style(
                ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {percent:>3}% {msg}")
                    .expect("valid template")
                    .progress_chars("=> "),
            );
            bar
        });
        Self {
            bar,
            stage: Mutex::new(String::new()),
        }
    }

    /// The pipeline's progress callback.
    pub fn update(&self, stage: &str, fraction: f64) {
        let Some(bar) = &self.bar else { return };
        let mut current = self.stage.lock().expect("stage lock");
        if *current != stage {
            *current = stage.to_string();
            bar.set_message(stage.to_string());
        }
        bar.set_position((fraction.clamp(0.0, 1.0) * 1000.0) as u64);
    }

    pub fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}
