//! The evaluation as text: the lines `vrprops eval` and `vrprops demo` print.

use super::EvalReport;

impl EvalReport {
    /// One line for the test set, one for the test set with the depth fit, one per tracked
    /// sequence and one per sequence with the prop taken away.
    pub fn to_lines(&self) -> Vec<String> {
        let weight_mae = |v: &[f32]| crate::stats::mean(v).unwrap_or(0.0);
        let (p, t) = (&self.prop, &self.test);
        let mut out = vec![format!(
            "{p}: test set ({} crops): MSE per standardised parameter {:.3}, rotation median \
             {:.1} deg (p90 {:.1}), mean weight MAE {:.3}, {:.2} ms per prediction",
            t.samples,
            t.mse_per_param,
            t.rotation_median_deg,
            t.rotation_p90_deg,
            weight_mae(&t.weight_mae),
            t.predict_ms
        )];
        if let Some(f) = &t.depth_fit {
            out.push(format!(
                "{p}: test set with the depth fit: MSE per standardised parameter {:.3}, \
                 rotation median {:.1} deg (p90 {:.1}), position median {:.1} mm (p90 {:.1}), \
                 mean weight MAE {:.3}, {:.2} ms per fit, {} not fitted",
                f.mse_per_param,
                f.rotation_median_deg,
                f.rotation_p90_deg,
                f.position_median_mm,
                f.position_p90_mm,
                weight_mae(&f.weight_mae),
                f.fit_ms,
                f.unfitted
            ));
        }
        for q in &self.sequences {
            let t = &q.tracking;
            out.push(format!(
                "{p} ({}): tracking ({} frames, {} valid, {} of {} in view tracked, {} valid out \
                 of view): rotation median {:.1} deg (p90 {:.1}), position median {:.1} mm (p90 \
                 {:.1}), vertex RMS median {:.2} mm (mean shape {:.2} mm), hand cover median \
                 {:.0}%, {:.1} fps (network {:.1} ms)",
                q.scene,
                t.frames,
                t.valid_frames,
                t.tracked_in_view,
                t.in_view_frames,
                t.valid_out_of_view,
                t.rotation_deg.median,
                t.rotation_deg.p90,
                t.position_mm.median,
                t.position_mm.p90,
                t.vertex_rms_mm.median,
                t.vertex_rms_mean_shape_mm.median,
                100.0 * t.hand_cover.median,
                t.fps,
                t.inference_ms
            ));
            if let Some(w) = &t.away {
                out.push(format!(
                    "{p} ({}): away: lost {:?} frames after the centroid left the view, {} valid \
                     of {} frames entirely out of view ({} valid while partly visible), valid \
                     again {:?} frames after it came back",
                    q.scene,
                    w.lost_after_frames,
                    w.valid_while_away,
                    w.away_frames,
                    w.valid_partly_out,
                    w.reacquired_after_frames
                ));
            }
        }
        out
    }
}
