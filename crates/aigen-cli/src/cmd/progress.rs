//! The trainers' progress on a terminal: one bar per stage for the speaker, the critic and the
//! follower, and their evaluations as lines.

use aigen_data::trainlog::LogRecord;
use aigen_train::trainer::{Event, Observer};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// Draws one progress bar per stage (loss, steps/s, ETA) on a terminal, for every trainer (speaker, critic, follower); logs evaluations.
pub struct Progress {
    bar: Option<ProgressBar>,
}

impl Progress {
    pub fn new() -> Progress {
        Progress { bar: None }
    }

    /// A line above the bar (or on stderr before there is one).
    fn say(&self, line: &str) {
        match &self.bar {
            Some(b) => b.println(line),
            None => eprintln!("{line}"),
        }
    }
}

impl Observer for Progress {
    fn event(&mut self, event: Event) {
        match event {
            Event::StageStart { stage, total, done } => {
                if let Some(b) = self.bar.take() {
                    b.finish_and_clear();
                }
                let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
                bar.set_style(
                    ProgressStyle::with_template(
                        "{prefix:>11} {bar:30} {pos}/{len} {msg} [{elapsed} < {eta}, {per_sec}]",
                    )
                    .expect("valid template"),
                );
                bar.set_prefix(format!("{stage:?}").to_lowercase());
                bar.set_position(done);
                self.bar = Some(bar);
            }
            Event::Record(LogRecord::MleStep(r)) => {
                if let Some(b) = &self.bar {
                    b.set_position(r.step);
                    b.set_message(format!("loss {:.3}", r.loss));
                }
            }
            Event::Record(LogRecord::AdversarialStep(r)) => {
                if let Some(b) = &self.bar {
                    b.set_position(r.step);
                    b.set_message(format!(
                        "D(real) {:.2} D(fake) {:.2} fake len {:.0}",
                        r.d_real, r.d_fake, r.fake_len_p50
                    ));
                }
            }
            Event::Record(LogRecord::Eval(r)) => {
                let na = f64::NAN;
                let line = format!(
                    "eval {} step {}: CIDEr {:.3}  BLEU-4 {:.3}  Div-2 {:.3}  length {:.1}  e.g. \"{}\"",
                    r.stage,
                    r.step,
                    r.cider.unwrap_or(na),
                    r.bleu_4.unwrap_or(na),
                    r.val_div2,
                    r.val_mean_length,
                    r.samples.first().map_or("", String::as_str)
                );
                self.say(&line);
            }
            Event::Record(LogRecord::CriticStep(r)) => {
                if let Some(b) = &self.bar {
                    b.set_position(r.step);
                    b.set_message(format!("loss {:.3} acc {:.2}", r.loss, r.accuracy));
                }
            }
            Event::Record(LogRecord::CriticEval(r)) => {
                let kinds: Vec<String> = r.auc.iter().map(|(k, a)| format!("{k} {a:.3}")).collect();
                let line = format!(
                    "eval critic step {}: mean AUC {:.3}{}  ({})",
                    r.step,
                    r.mean_auc,
                    if r.best { " (best)" } else { "" },
                    kinds.join(", ")
                );
                self.say(&line);
            }
            Event::Record(LogRecord::FollowerStep(r)) => {
                if let Some(b) = &self.bar {
                    b.set_position(r.step);
                    b.set_message(format!(
                        "{} loss {:.3} acc {:.2}",
                        r.stage, r.loss, r.accuracy
                    ));
                }
            }
            Event::Record(LogRecord::FollowerEval(r)) => {
                let mut line = format!(
                    "eval step {} {}: SR {:.2} SPL {:.2} OSR {:.2} TL {:.2}",
                    r.step,
                    r.split,
                    100.0 * r.sr,
                    100.0 * r.spl,
                    100.0 * r.osr,
                    r.tl
                );
                if let (Some(g), Some(gp)) = (r.rgs, r.rgspl) {
                    line.push_str(&format!(" RGS {:.2} RGSPL {:.2}", 100.0 * g, 100.0 * gp));
                }
                if r.best {
                    line.push_str(" (best)");
                }
                self.say(&line);
            }
            Event::Message(m) => self.say(m),
        }
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        if let Some(b) = self.bar.take() {
            b.finish_and_clear();
        }
    }
}
