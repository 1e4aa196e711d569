//! One progress event for every long command: `vrprops build` reports them to its caller, and
//! with `--progress json` every long command (build, simulate, dataset, train) prints one a line
//! on stdout, the schema the Unity editor reads (`unity-package/Editor/BuildProgress.cs`).

use serde::Serialize;

/// How far a long command is. Serialised as one JSON object: `stage`, `fraction`, `overall`,
/// `eta_s` (null when unknown), `message`, and `detail` when the stage has more to say (a
/// training step's epoch and loss, an epoch's metrics).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Event {
    /// The stage: import, simulate, align, blendshapes, dataset, train, package; "build" for
    /// the end of a build.
    pub stage: &'static str,
    /// Progress within the stage, 0..1.
    pub fraction: f64,
    /// Progress of the whole command, 0..1 (a build weights its stages by their usual share of
    /// the time; a one-stage command repeats `fraction`).
    pub overall: f64,
    /// Estimated seconds left in the stage, when known.
    pub eta_s: Option<f64>,
    /// A human message.
    pub message: String,
    /// Stage-specific numbers, when there are any.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub detail: Option<serde_json::Value>,
    /// A milestone a person wants in the log (a stage done, an epoch's metrics), not only on
    /// the bar. Not serialised.
    #[serde(skip)]
    pub logged: bool,
}

impl Event {
    /// An event; `fraction` and `overall` are clamped to 0..1, a non-finite or negative ETA
    /// dropped.
    pub fn new(
        stage: &'static str,
        fraction: f64,
        overall: f64,
        eta_s: Option<f64>,
        message: String,
    ) -> Event {
        let unit = |v: f64| {
            if v.is_finite() {
                v.clamp(0.0, 1.0)
            } else {
                0.0
            }
        };
        Event {
            stage,
            fraction: unit(fraction),
            overall: unit(overall),
            eta_s: eta_s.filter(|v| v.is_finite() && *v >= 0.0),
            message,
            detail: None,
            logged: false,
        }
    }

    /// The event of a one-stage command that has done `done` of `total` items in `elapsed_s`
    /// seconds (the ETA extrapolates the rate so far).
    pub fn count(stage: &'static str, done: u64, total: u64, elapsed_s: f64) -> Event {
        let frac = done as f64 / total.max(1) as f64;
        let eta = (done > 0).then(|| elapsed_s / frac - elapsed_s);
        Event::new(stage, frac, frac, eta, format!("{done}/{total}"))
    }

    /// With stage-specific numbers.
    pub fn with_detail(self, detail: serde_json::Value) -> Event {
        Event {
            detail: Some(detail),
            ..self
        }
    }

    /// Marked as a milestone for the log.
    pub fn logged(self) -> Event {
        Event {
            logged: true,
            ..self
        }
    }

    /// The JSON line `--progress json` prints.
    pub fn json_line(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn events_clamp_and_serialise_one_schema() {
        let e = Event::count("simulate", 25, 100, 10.0);
        assert_eq!((e.fraction, e.overall, e.eta_s), (0.25, 0.25, Some(30.0)));
        let v: serde_json::Value = serde_json::from_str(&e.json_line()).unwrap();
        assert_eq!(v["stage"], "simulate");
        assert_eq!(v["message"], "25/100");
        assert!(v.get("detail").is_none());
        let s = Event::count("dataset", 0, 0, 0.0);
        assert_eq!((s.fraction, s.eta_s), (0.0, None));
        let t = Event::new("train", 1.7, f64::NAN, Some(f64::INFINITY), "x".into())
            .with_detail(serde_json::json!({"epoch": 2}));
        assert_eq!((t.fraction, t.overall, t.eta_s), (1.0, 0.0, None));
        let v: serde_json::Value = serde_json::from_str(&t.json_line()).unwrap();
        assert_eq!(v["detail"]["epoch"], 2);
    }
}
