//! The default damper model's structure-of-arrays bank: per-step coefficients of up to
//! [`MAX_DAMPERS`] dampers in lanes of four.

use super::MAX_DAMPERS;
use crate::model::indices::upto;

/// Dampers evaluated together in the default model's bank.
pub(super) const LANES: usize = 4;
/// Lane groups covering [`MAX_DAMPERS`].
pub(super) const CHUNKS: usize = MAX_DAMPERS / LANES;

/// One value per damper, grouped in lanes.
pub(super) type Lanes = [[f64; LANES]; CHUNKS];

/// The default damper model's per-step coefficients and branch weights for all dampers, as
/// structure of arrays in lanes of four (padded with zeros).
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct PolyBank {
    pub(super) v_lim: f64,
    pub(super) w: Lanes,
    pub(super) m1: Lanes,
    pub(super) m3: Lanes,
    pub(super) m5: Lanes,
    pub(super) d0: Lanes,
    pub(super) d2: Lanes,
    pub(super) d4: Lanes,
    pub(super) d6: Lanes,
    pub(super) c_post: Lanes,
}

/// The bank's eight per-step values as lines in the current: value = base + slope·I, in the
/// order m1, m3, m5, d0, d2, d4, d6, c_post. Computed once per simulator with the same
/// operations as [`DamperModel::hold`] so both paths agree to the last bit.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct BankLines {
    pub(super) pos_b: [f64; 7],
    pub(super) pos_c: [f64; 7],
    pub(super) neg_b: [f64; 7],
    pub(super) neg_c: [f64; 7],
    pub(super) c_post: [f64; 2],
}

impl PolyBank {
    /// Loads the coefficients of dampers `0..nd` at their held currents, with the branch
    /// weights `w`. Lane by lane, so the arithmetic vectorises across dampers; the operations
    /// are those of [`DamperModel::hold`] (a_i = b_i + c_i I per branch, then the half sum or
    /// half difference), so both paths agree to the last bit.
    #[inline(always)]
    pub(super) fn load(
        &mut self,
        k: &BankLines,
        nd: usize,
        current: &[f64; MAX_DAMPERS],
        w: &[f64; MAX_DAMPERS],
    ) {
        let chunks = nd.div_ceil(LANES).min(CHUNKS);
        for c in upto(chunks) {
            let mut i = [0.0; LANES];
            let mut wl = [0.0; LANES];
            for l in upto(LANES) {
                // padding lanes carry zero coefficients whatever their current
                if c * LANES + l < nd {
                    i[l] = current[c * LANES + l];
                    wl[l] = w[c * LANES + l];
                }
            }
            let line = |j: usize, odd: bool| {
                let mut out = [0.0; LANES];
                for l in upto(LANES) {
                    let ap = k.pos_b[j] + k.pos_c[j] * i[l];
                    let an = k.neg_b[j] + k.neg_c[j] * i[l];
                    out[l] = if odd {
                        0.5 * (ap + an)
                    } else {
                        0.5 * (ap - an)
                    };
                }
                out
            };
            self.m1[c] = line(1, true);
            self.m3[c] = line(3, true);
            self.m5[c] = line(5, true);
            self.d0[c] = line(0, false);
            self.d2[c] = line(2, false);
            self.d4[c] = line(4, false);
            self.d6[c] = line(6, false);
            for l in upto(LANES) {
                self.c_post[c][l] = k.c_post[0] + k.c_post[1] * i[l];
            }
            // padding lanes: zero coefficients, so they add exact zeros
            for l in upto(LANES) {
                if c * LANES + l >= nd {
                    for a in [
                        &mut self.m1,
                        &mut self.m3,
                        &mut self.m5,
                        &mut self.d0,
                        &mut self.d2,
                        &mut self.d4,
                        &mut self.d6,
                        &mut self.c_post,
                    ] {
                        a[c][l] = 0.0;
                    }
                }
            }
            self.w[c] = wl;
        }
    }
}
