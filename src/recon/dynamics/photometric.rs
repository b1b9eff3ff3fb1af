//! The photometric term of the dynamics loop (REC-MV's surface rendering, with a closed-form appearance
//! in place of its colour network): each garment vertex has one albedo, lit in every frame by
//! second-order spherical harmonics of its posed normal (one lighting for the whole scene), and its
//! colour residual against the frame pulls it along the image's gradient.
//!
//! Albedos (a running mean of what the frames show) and the lighting (least squares over recent samples)
//! are re-estimated as the loop runs; only the sampling position carries a gradient, not the normal.

use nalgebra::{SMatrix, SVector};

use crate::camera::Camera;
use crate::geometry::mesh::vertex_normals;
use crate::metrics::SplitMix64;

/// A frame's colours at the working size, 0..1 as stored, row-major.
pub struct Image<'a> {
    pub width: usize,
    pub height: usize,
    pub rgb: &'a [[f32; 3]],
}

impl Image<'_> {
    /// Bilinear colour at pixel coordinates (pixel centres at integers); the caller keeps `uv` one
    /// pixel inside the border.
    fn sample(&self, [u, v]: [f32; 2]) -> [f32; 3] {
        let (x0, y0) = (u.floor(), v.floor());
        let (fx, fy) = (u - x0, v - y0);
        let (x0, y0) = (x0 as usize, y0 as usize);
        let at = |x: usize, y: usize| self.rgb[y.min(self.height - 1) * self.width + x.min(self.width - 1)];
        let (a, b, c, d) = (at(x0, y0), at(x0 + 1, y0), at(x0, y0 + 1), at(x0 + 1, y0 + 1));
        std::array::from_fn(|k| {
            (a[k] * (1.0 - fx) + b[k] * fx) * (1.0 - fy) + (c[k] * (1.0 - fx) + d[k] * fx) * fy
        })
    }

    /// The colour's derivative along u and v, by central differences a pixel either side: smoother than
    /// the bilinear patch's own, which jumps at every pixel border.
    fn gradient(&self, [u, v]: [f32; 2]) -> [[f32; 3]; 2] {
        let (l, r) = (self.sample([u - 1.0, v]), self.sample([u + 1.0, v]));
        let (t, b) = (self.sample([u, v - 1.0]), self.sample([u, v + 1.0]));
        [
            std::array::from_fn(|k| 0.5 * (r[k] - l[k])),
            std::array::from_fn(|k| 0.5 * (b[k] - t[k])),
        ]
    }
}

/// The nine real spherical harmonics of degree at most 2 at unit direction `n` (constants folded in).
pub fn harmonics(n: [f32; 3]) -> [f32; 9] {
    let [x, y, z] = n;
    [
        0.282_095,
        0.488_603 * y,
        0.488_603 * z,
        0.488_603 * x,
        1.092_548 * x * y,
        1.092_548 * y * z,
        0.315_392 * (3.0 * z * z - 1.0),
        1.092_548 * x * z,
        0.546_274 * (x * x - y * y),
    ]
}

/// What one garment's frame contributed: the summed squared residual and how many vertices it covered.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FrameResidual {
    pub loss: f64,
    pub samples: usize,
}

/// Where a garment stands in one frame, as the term needs it.
pub struct PosedGarment<'a> {
    pub garment: usize,
    pub world: &'a [[f32; 3]],
    pub faces: &'a [[u32; 3]],
    /// The nearest depth over every mesh drawn (the garments and the body) per working pixel.
    pub depth: &'a [f32],
    /// The garment's parsing label at the working size, not dilated.
    pub label: &'a [bool],
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhotometricOptions {
    /// Weight of the mean squared colour residual (0..1 colour units) over the sampled vertices.
    pub weight: f32,
    /// Vertices sampled per garment and frame among those visible.
    pub samples: usize,
    /// Residuals (colour distance) past this are taken for occlusion or a parsing error and ignored.
    pub outlier: f32,
    /// A vertex counts as seen when at most this far (metres) behind the nearest surface at its pixel.
    pub depth_tolerance: f32,
}

impl Default for PhotometricOptions {
    fn default() -> Self {
        Self {
            weight: 0.0,
            samples: 1024,
            outlier: 0.25,
            depth_tolerance: 0.01,
        }
    }
}

/// Frames an albedo averages over at most: later views replace early ones as the geometry settles.
const ALBEDO_MEMORY: f32 = 10.0;
/// How much of the lighting's normal equations each new frame keeps.
const LIGHTING_DECAY: f64 = 0.9;

/// The appearance the term compares against: per garment and vertex an albedo and how often it was seen,
/// and the lighting shared by all garments and frames (grey, the camera and lights fixed in the world).
pub struct Appearance {
    albedo: Vec<Vec<[f32; 3]>>,
    seen: Vec<Vec<f32>>,
    lighting: [f32; 9],
    normal_matrix: SMatrix<f64, 9, 9>,
    normal_rhs: SVector<f64, 9>,
}

impl Appearance {
    /// Unseen albedos and flat lighting (shading 1 everywhere) for garments of `vertices` vertices each.
    pub fn new(vertices: &[usize]) -> Self {
        let mut lighting = [0.0; 9];
        lighting[0] = 1.0 / harmonics([0.0, 0.0, 1.0])[0];
        Self {
            albedo: vertices.iter().map(|&n| vec![[0.0; 3]; n]).collect(),
            seen: vertices.iter().map(|&n| vec![0.0; n]).collect(),
            lighting,
            normal_matrix: SMatrix::zeros(),
            normal_rhs: SVector::zeros(),
        }
    }

    pub fn shading(&self, n: [f32; 3]) -> f32 {
        harmonics(n).iter().zip(&self.lighting).map(|(y, l)| y * l).sum()
    }

    pub fn albedo(&self, garment: usize, vertex: usize) -> Option<[f32; 3]> {
        (self.seen[garment][vertex] > 0.0).then(|| self.albedo[garment][vertex])
    }

    /// One garment in one frame: the colour residual's world gradient of each sampled visible vertex,
    /// added to `gradient`; then the vertices' albedos and the lighting's equations take the frame in.
    pub fn frame(
        &mut self,
        posed: &PosedGarment,
        (image, camera): (&Image, &Camera),
        options: &PhotometricOptions,
        rng: &mut SplitMix64,
        gradient: &mut [[f32; 3]],
    ) -> FrameResidual {
        let mut visible = self.visible(posed, image, camera, options);
        if visible.is_empty() {
            return FrameResidual::default();
        }
        let normals = vertex_normals(posed.world, posed.faces);
        let take = options.samples.min(visible.len());
        // A partial Fisher-Yates shuffle: `take` distinct vertices.
        for i in 0..take {
            let j = i + (rng.next_u64() % (visible.len() - i) as u64) as usize;
            visible.swap(i, j);
        }
        let scale = 2.0 * options.weight / take as f32;
        let mut residual = FrameResidual::default();
        let mut observed = Vec::with_capacity(take);
        for &(v, uv) in &visible[..take] {
            let colour = image.sample(uv);
            let shade = self.shading(normals[v]);
            observed.push((v, colour, normals[v]));
            let Some(albedo) = self.albedo(posed.garment, v) else {
                continue;
            };
            let r: [f32; 3] = std::array::from_fn(|k| colour[k] - albedo[k] * shade);
            let r2 = r.iter().map(|x| x * x).sum::<f32>();
            if r2 > options.outlier * options.outlier {
                continue;
            }
            residual.loss += r2 as f64;
            residual.samples += 1;
            let [du, dv] = image.gradient(uv);
            let g = [
                (0..3).map(|k| r[k] * du[k]).sum::<f32>(),
                (0..3).map(|k| r[k] * dv[k]).sum::<f32>(),
            ];
            let jac = camera.pixel_jacobian(posed.world[v]);
            for c in 0..3 {
                gradient[v][c] += scale * (jac[0][c] * g[0] + jac[1][c] * g[1]);
            }
        }
        self.take_in(posed.garment, &observed);
        residual
    }

    /// The vertices of `posed` the frame shows well inside their label, with their pixel coordinates.
    fn visible(
        &self,
        posed: &PosedGarment,
        image: &Image,
        camera: &Camera,
        options: &PhotometricOptions,
    ) -> Vec<(usize, [f32; 2])> {
        let (w, h) = (image.width, image.height);
        let inside =
            |x: usize, y: usize| (y - 1..=y + 1).all(|j| (x - 1..=x + 1).all(|i| posed.label[j * w + i]));
        posed
            .world
            .iter()
            .enumerate()
            .filter_map(|(v, &p)| {
                let ([u, t], z) = camera.project_with_depth(p);
                let (px, py) = (u.round(), t.round());
                if z <= 0.0 || px < 2.0 || py < 2.0 || px >= w as f32 - 2.0 || py >= h as f32 - 2.0 {
                    return None;
                }
                let (x, y) = (px as usize, py as usize);
                let seen = z <= posed.depth[y * w + x] + options.depth_tolerance;
                (seen && inside(x, y)).then_some((v, [u, t]))
            })
            .collect()
    }

    /// Folds a frame's observations (vertex, colour, normal) into the albedos and the lighting, then
    /// refits the lighting with its constant term held, which fixes the albedo-lighting scale.
    fn take_in(&mut self, garment: usize, observed: &[(usize, [f32; 3], [f32; 3])]) {
        self.normal_matrix *= LIGHTING_DECAY;
        self.normal_rhs *= LIGHTING_DECAY;
        for &(v, colour, n) in observed {
            let y = harmonics(n);
            if let Some(albedo) = self.albedo(garment, v) {
                for k in 0..3 {
                    let row = SVector::<f64, 9>::from_fn(|i, _| (albedo[k] * y[i]) as f64);
                    self.normal_matrix += row * row.transpose();
                    self.normal_rhs += row * colour[k] as f64;
                }
            }
            let shade = self.shading(n).max(0.05);
            let seen = &mut self.seen[garment][v];
            let keep = *seen / (*seen + 1.0);
            let albedo = &mut self.albedo[garment][v];
            for k in 0..3 {
                albedo[k] = keep * albedo[k] + (1.0 - keep) * colour[k] / shade;
            }
            *seen = (*seen + 1.0).min(ALBEDO_MEMORY);
        }
        self.refit_lighting();
    }

    /// Least squares for the eight non-constant coefficients with the constant one held; kept as it was
    /// when the samples cannot tell them apart.
    fn refit_lighting(&mut self) {
        let (a, b) = (&self.normal_matrix, &self.normal_rhs);
        if a[(0, 0)] <= 0.0 {
            return;
        }
        let c0 = self.lighting[0] as f64;
        let free =
            a.fixed_view::<8, 8>(1, 1).into_owned() + SMatrix::<f64, 8, 8>::identity() * 1e-6 * a[(0, 0)];
        let rhs = b.fixed_rows::<8>(1).into_owned() - a.fixed_view::<8, 1>(1, 0) * c0;
        if let Some(x) = free.cholesky().map(|c| c.solve(&rhs)) {
            for i in 0..8 {
                self.lighting[i + 1] = x[i] as f32;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SIZE: usize = 64;
    const FOCAL: f32 = 100.0;
    const DEPTH: f32 = 2.0;

    /// A smooth texture in pixel coordinates, different in every channel.
    fn texture(u: f32, v: f32) -> [f32; 3] {
        [
            0.5 + 0.3 * (u / 10.0).sin(),
            0.4 + 0.2 * (v / 9.0).cos(),
            0.5 + 0.1 * ((u + v) / 12.0).sin(),
        ]
    }

    /// A grid of vertices at depth 2 in front of an identity camera, each on a pixel centre, shifted by
    /// `shift` metres along x.
    fn plane(shift: f32) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
        let n = 30;
        let pixel = DEPTH / FOCAL;
        let vertices = (0..n * n)
            .map(|i| {
                let (x, y) = ((i % n) as f32 - 15.0, (i / n) as f32 - 15.0);
                [x * pixel + shift, y * pixel, DEPTH]
            })
            .collect();
        let mut faces = Vec::new();
        for y in 0..n - 1 {
            for x in 0..n - 1 {
                let i = (y * n + x) as u32;
                faces.push([i, i + 1, i + n as u32]);
                faces.push([i + 1, i + n as u32 + 1, i + n as u32]);
            }
        }
        (vertices, faces)
    }

    /// The term's gradient along x of every vertex shifted together, against central differences of the
    /// loss written out from the analytic texture (albedos taken from the unshifted frame).
    #[test]
    fn gradient_matches_finite_differences_of_the_colour_loss() {
        let camera = Camera::identity(FOCAL as f64, FOCAL as f64, 32.0, 32.0);
        let rgb: Vec<[f32; 3]> = (0..SIZE * SIZE)
            .map(|i| texture((i % SIZE) as f32, (i / SIZE) as f32))
            .collect();
        let image = Image {
            width: SIZE,
            height: SIZE,
            rgb: &rgb,
        };
        let (depth, label) = (vec![f32::INFINITY; SIZE * SIZE], vec![true; SIZE * SIZE]);
        let options = PhotometricOptions {
            weight: 1.0,
            samples: usize::MAX,
            ..Default::default()
        };
        let mut appearance = Appearance::new(&[900]);
        let mut rng = SplitMix64::new(1);
        let (rest, faces) = plane(0.0);
        let first = PosedGarment {
            garment: 0,
            world: &rest,
            faces: &faces,
            depth: &depth,
            label: &label,
        };
        let mut unused = vec![[0.0; 3]; rest.len()];
        appearance.frame(&first, (&image, &camera), &options, &mut rng, &mut unused);
        // A pixel to the right: every sample lands on a pixel centre, where the image is the texture.
        let shift = DEPTH / FOCAL;
        let (moved, _) = plane(shift);
        let second = PosedGarment {
            garment: 0,
            world: &moved,
            faces: &faces,
            depth: &depth,
            label: &label,
        };
        let mut gradient = vec![[0.0; 3]; rest.len()];
        let residual = appearance.frame(&second, (&image, &camera), &options, &mut rng, &mut gradient);
        assert_eq!(residual.samples, rest.len(), "{residual:?}");
        let sampled: Vec<usize> = (0..rest.len()).filter(|&v| gradient[v] != [0.0; 3]).collect();
        let loss = |dx: f64| -> f64 {
            sampled
                .iter()
                .map(|&v| {
                    let [x, y, z] = rest[v].map(|c| c as f64);
                    let (u0, v0) = (32.0 + FOCAL as f64 * x / z, 32.0 + FOCAL as f64 * y / z);
                    let albedo = texture(u0 as f32, v0 as f32);
                    let seen = texture((u0 + FOCAL as f64 * (shift as f64 + dx) / z) as f32, v0 as f32);
                    (0..3)
                        .map(|k| (seen[k] - albedo[k]) as f64)
                        .map(|r| r * r)
                        .sum::<f64>()
                })
                .sum::<f64>()
                / residual.samples as f64
        };
        let h = 1e-4;
        let expected = (loss(h) - loss(-h)) / (2.0 * h);
        let got: f64 = sampled.iter().map(|&v| gradient[v][0] as f64).sum();
        assert!(expected > 0.0, "a rightward shift raises the loss: {expected}");
        assert!((got - expected).abs() < 0.01 * expected, "{got} vs {expected}");
    }

    /// A textured plane turning in front of the camera under a light brighter from one side: after a few
    /// turns the lighting estimate's ratios between the plane's orientations are the light's, and each
    /// albedo times its shading gives back what the camera saw.
    #[test]
    fn lighting_and_albedo_separate_on_a_turning_plane() {
        let camera = Camera::identity(FOCAL as f64, FOCAL as f64, 32.0, 32.0);
        let truth = |n: [f32; 3]| 0.7 + 0.3 * n[0];
        let albedo = |a: f32, b: f32| [0.5 + 0.2 * (a * 40.0).sin(), 0.4 + 0.1 * (b * 30.0).cos(), 0.6];
        let (flat, faces) = plane(0.0);
        let turned = |angle: f32| -> (Vec<[f32; 3]>, Vec<[f32; 3]>) {
            let (c, s) = (angle.cos(), angle.sin());
            let world: Vec<[f32; 3]> = flat.iter().map(|p| [c * p[0], p[1], DEPTH - s * p[0]]).collect();
            // Each pixel shows the plane point its ray meets: canonical (a, b) from the plane's axes.
            let n = [s, 0.0, c];
            let rgb = (0..SIZE * SIZE)
                .map(|i| {
                    let d = [
                        ((i % SIZE) as f32 - 32.0) / FOCAL,
                        ((i / SIZE) as f32 - 32.0) / FOCAL,
                        1.0,
                    ];
                    let t = n[2] * DEPTH / (n[0] * d[0] + n[2] * d[2]);
                    let x = [t * d[0], t * d[1], t * d[2] - DEPTH];
                    let a = x[0] * c - x[2] * s;
                    albedo(a, x[1]).map(|k| k * truth(n))
                })
                .collect();
            (world, rgb)
        };
        let angles = [-0.5f32, -0.25, 0.0, 0.25, 0.5];
        let (depth, label) = (vec![f32::INFINITY; SIZE * SIZE], vec![true; SIZE * SIZE]);
        let options = PhotometricOptions {
            weight: 0.0,
            samples: usize::MAX,
            ..Default::default()
        };
        let mut appearance = Appearance::new(&[flat.len()]);
        let mut rng = SplitMix64::new(2);
        let mut unused = vec![[0.0; 3]; flat.len()];
        for _ in 0..6 {
            for &angle in &angles {
                let (world, rgb) = turned(angle);
                let image = Image {
                    width: SIZE,
                    height: SIZE,
                    rgb: &rgb,
                };
                let posed = PosedGarment {
                    garment: 0,
                    world: &world,
                    faces: &faces,
                    depth: &depth,
                    label: &label,
                };
                appearance.frame(&posed, (&image, &camera), &options, &mut rng, &mut unused);
            }
        }
        let normal = |angle: f32| [angle.sin(), 0.0, angle.cos()];
        for &angle in &angles {
            let (got, want) = (
                appearance.shading(normal(angle)) / appearance.shading(normal(0.0)),
                truth(normal(angle)) / truth(normal(0.0)),
            );
            assert!((got - want).abs() < 0.02 * want, "angle {angle}: {got} vs {want}");
        }
        let v = 15 * 30 + 15;
        let seen = appearance.albedo(0, v).expect("the centre vertex is always seen");
        let want = albedo(flat[v][0], flat[v][1]).map(|k| k * truth(normal(0.5)));
        let got = seen.map(|k| k * appearance.shading(normal(0.5)));
        for k in 0..3 {
            assert!((got[k] - want[k]).abs() < 0.02, "{got:?} vs {want:?}");
        }
    }
}
