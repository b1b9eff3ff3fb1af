//! Feature curves in canonical space in REC-MV's intersection-free parameterisation, and their rigid
//! transform: a centre, unit radial directions and a plane normal, with two learnable steps per point.
//!
//! Point i is `c + d_i * r_i * relu(a_i) + b_i * n` (a_i starts at 1, b_i at 0): a radial "star" about the
//! centre that cannot cross itself. The rigid stage moves the whole star: `c + T + R (s (p - c))`.

use nalgebra::{Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use crate::garment::{CurveName, GarmentType};

/// Points per curve (REC-MV resamples its curves to 200; 100 keep the CPU budget and still resolve cuffs).
pub const CURVE_POINTS: usize = 100;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Curve3d {
    pub garment: GarmentType,
    pub name: CurveName,
    pub center: [f64; 3],
    pub normal: [f64; 3],
    pub dirs: Vec<[f64; 3]>,
    pub radii: Vec<f64>,
    pub a: Vec<f64>,
    pub b: Vec<f64>,
}

pub fn v3(p: [f64; 3]) -> Vector3<f64> {
    Vector3::new(p[0], p[1], p[2])
}
pub fn a3(v: Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

impl Curve3d {
    /// A curve through the closed polyline `loop_points` (ordered), resampled to `n` points evenly by length.
    pub fn from_loop(garment: GarmentType, name: CurveName, loop_points: &[[f32; 3]], n: usize) -> Self {
        let pts = resample_closed(loop_points, n);
        let c = pts.iter().fold(Vector3::zeros(), |acc, p| acc + v3(*p)) / n as f64;
        let mut normal = Vector3::zeros();
        let dirs: Vec<Vector3<f64>> = pts
            .iter()
            .map(|p| (v3(*p) - c).try_normalize(1e-12).unwrap_or(Vector3::x()))
            .collect();
        for i in 0..n {
            normal += dirs[i].cross(&dirs[(i + 1) % n]);
        }
        let normal = normal.try_normalize(1e-12).unwrap_or(Vector3::y());
        Self {
            garment,
            name,
            center: a3(c),
            normal: a3(normal),
            dirs: dirs.iter().map(|d| a3(*d)).collect(),
            radii: pts.iter().map(|p| (v3(*p) - c).norm()).collect(),
            a: vec![1.0; n],
            b: vec![0.0; n],
        }
    }

    /// Mean of the curve's points.
    pub fn centroid(&self) -> [f64; 3] {
        let pts = self.points();
        let n = pts.len().max(1) as f64;
        [0, 1, 2].map(|k| pts.iter().map(|p| p[k]).sum::<f64>() / n)
    }

    pub fn len(&self) -> usize {
        self.dirs.len()
    }
    pub fn is_empty(&self) -> bool {
        self.dirs.is_empty()
    }

    pub fn points(&self) -> Vec<[f64; 3]> {
        (0..self.len()).map(|i| self.point(i)).collect()
    }

    pub fn point(&self, i: usize) -> [f64; 3] {
        let s = self.radii[i] * self.a[i].max(0.0);
        [0, 1, 2].map(|k| self.center[k] + self.dirs[i][k] * s + self.b[i] * self.normal[k])
    }

    /// Applies a rigid transform with radial scale about the centre, baking it into the curve.
    pub fn apply_rigid(&mut self, rigid: &Rigid) {
        let r = rigid.rotation();
        let pts: Vec<Vector3<f64>> = self.points().into_iter().map(v3).collect();
        let c = v3(self.center);
        let moved: Vec<[f32; 3]> = pts
            .iter()
            .map(|p| a3(c + v3(rigid.translation) + r * ((p - c) * rigid.scale)).map(|x| x as f32))
            .collect();
        let n = self.len();
        *self = Curve3d::from_loop_exact(self.garment, self.name, &moved, n);
    }

    /// Like `from_loop` but keeps the given points exactly (no resampling).
    fn from_loop_exact(garment: GarmentType, name: CurveName, pts: &[[f32; 3]], n: usize) -> Self {
        debug_assert_eq!(pts.len(), n);
        let mut c = Self::from_loop(garment, name, pts, n);
        // from_loop resamples by length; for the exact points recompute directions from the points given.
        let center = pts
            .iter()
            .fold(Vector3::zeros(), |acc, p| acc + v3(p.map(|x| x as f64)))
            / n as f64;
        c.center = a3(center);
        c.dirs = pts
            .iter()
            .map(|p| {
                a3((v3(p.map(|x| x as f64)) - center)
                    .try_normalize(1e-12)
                    .unwrap_or(Vector3::x()))
            })
            .collect();
        c.radii = pts
            .iter()
            .map(|p| (v3(p.map(|x| x as f64)) - center).norm())
            .collect();
        c
    }

    /// The curve's point at fraction `t` of its length from point 0 (linear between points).
    pub fn at_fraction(&self, t: f64) -> [f64; 3] {
        let pts = self.points();
        let n = pts.len();
        let seg: Vec<f64> = (0..n)
            .map(|i| (v3(pts[(i + 1) % n]) - v3(pts[i])).norm())
            .collect();
        let total: f64 = seg.iter().sum();
        let mut want = t.rem_euclid(1.0) * total;
        for i in 0..n {
            if want <= seg[i] || i == n - 1 {
                let f = if seg[i] > 0.0 {
                    (want / seg[i]).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                return a3(v3(pts[i]) + (v3(pts[(i + 1) % n]) - v3(pts[i])) * f);
            }
            want -= seg[i];
        }
        pts[0]
    }
}

/// A rigid change of one curve: radial scale about its centre, a rotation (axis-angle) about its centre,
/// and a translation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Rigid {
    pub scale: f64,
    pub rotation: [f64; 3],
    pub translation: [f64; 3],
}

impl Default for Rigid {
    fn default() -> Self {
        Self {
            scale: 1.0,
            rotation: [0.0; 3],
            translation: [0.0; 3],
        }
    }
}

impl Rigid {
    pub fn rotation(&self) -> Rotation3<f64> {
        Rotation3::new(v3(self.rotation))
    }
}

/// `n` points evenly spaced by length along a closed polyline, starting at its first point.
pub fn resample_closed(points: &[[f32; 3]], n: usize) -> Vec<[f64; 3]> {
    let m = points.len();
    if m == 0 || n == 0 {
        return Vec::new();
    }
    let p: Vec<Vector3<f64>> = points.iter().map(|q| v3(q.map(|x| x as f64))).collect();
    let seg: Vec<f64> = (0..m).map(|i| (p[(i + 1) % m] - p[i]).norm()).collect();
    let total: f64 = seg.iter().sum();
    if total <= 0.0 {
        return vec![a3(p[0]); n];
    }
    let mut out = Vec::with_capacity(n);
    let mut i = 0;
    let mut walked = 0.0;
    for k in 0..n {
        let want = total * k as f64 / n as f64;
        while i < m - 1 && walked + seg[i] < want {
            walked += seg[i];
            i += 1;
        }
        let f = if seg[i] > 0.0 {
            ((want - walked) / seg[i]).clamp(0.0, 1.0)
        } else {
            0.0
        };
        out.push(a3(p[i] + (p[(i + 1) % m] - p[i]) * f));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn circle(n: usize, r: f32) -> Vec<[f32; 3]> {
        (0..n)
            .map(|i| {
                let t = i as f32 / n as f32 * std::f32::consts::TAU;
                [r * t.cos(), 0.5, r * t.sin()]
            })
            .collect()
    }

    #[test]
    fn a_circle_is_reproduced_and_has_the_plane_normal() {
        let c = Curve3d::from_loop(GarmentType::LongPants, CurveName::LeftPant, &circle(37, 0.1), 100);
        assert_eq!(c.len(), 100);
        for p in c.points() {
            let r = (p[0] * p[0] + p[2] * p[2]).sqrt();
            assert!((r - 0.1).abs() < 2e-3 && (p[1] - 0.5).abs() < 1e-6);
        }
        assert!((c.normal[1].abs() - 1.0).abs() < 1e-9);
        // Negative radial steps clamp at the centre, so the star never turns inside out.
        let mut d = c.clone();
        d.a[3] = -2.0;
        let p = d.point(3);
        assert!((p[0] - d.center[0]).abs() < 1e-12 && (p[2] - d.center[2]).abs() < 1e-12);
    }

    #[test]
    fn rigid_scale_and_translation_move_the_star() {
        let mut c = Curve3d::from_loop(GarmentType::Skirt, CurveName::BottomCurve, &circle(64, 0.2), 64);
        let rigid = Rigid {
            scale: 1.5,
            rotation: [0.0, 0.3, 0.0],
            translation: [0.0, -0.1, 0.02],
        };
        c.apply_rigid(&rigid);
        for p in c.points() {
            let r = ((p[0]).powi(2) + (p[2] - 0.02).powi(2)).sqrt();
            assert!((r - 0.3).abs() < 3e-3, "{r}");
            assert!((p[1] - 0.4).abs() < 1e-6);
        }
        let q = c.at_fraction(0.5);
        assert!((q[1] - 0.4).abs() < 1e-6);
    }
}
