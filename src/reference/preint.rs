//! Pre-integrated DVR in f64 (SPEC §4), as `glsl/dvr_preint.comp` does it: each segment between
//! consecutive visible samples adds the table's entry for (front density, back density); a
//! clipped sample ends the run of segments; a segment whose ends are both at or below the
//! threshold adds nothing.

use super::{Ray, Reference};
use crate::transfer::preint::PreintTable;

impl Reference<'_> {
    pub(super) fn dvr_preint(&self, ray: &Ray, table: &PreintTable) -> [f64; 4] {
        let r = &self.scene.render;
        let mut color = [0.0; 3];
        let mut alpha = 0.0;
        let mut front: Option<f64> = None;
        for k in 0..r.max_steps {
            let t = ray.t_enter + (f64::from(k) + ray.jitter) * r.step;
            if t >= ray.t_exit {
                break;
            }
            let u = ray.eye_unit + t * ray.dir_unit;
            if self.clipped(u) {
                front = None;
                continue;
            }
            let d = self.field.density(u);
            if let Some(df) = front
                && df.max(d) > r.threshold
            {
                let s = table.sample(df, d);
                for (c, v) in color.iter_mut().zip(s) {
                    *c += (1.0 - alpha) * v;
                }
                alpha += (1.0 - alpha) * s[3];
                if alpha >= r.early_termination {
                    break;
                }
            }
            front = Some(d);
        }
        self.output(color, alpha)
    }
}
