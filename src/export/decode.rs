//! Reads a .glb written by this module back into per-frame positions and normals, via the `gltf` crate.
//! Tests use it to check round trips; later stages can use it to re-import a job's result.

use gltf::animation::util::{MorphTargetWeights, ReadOutputs};
use gltf::animation::{Interpolation, Property};

use super::ExportError;

/// One garment node as a viewer would play it: every keyframe's node-local positions and normals.
#[derive(Debug, Clone, PartialEq)]
pub struct DecodedGarment {
    pub node_name: String,
    pub mesh_name: Option<String>,
    /// The node's `extras` (null when absent).
    pub extras: serde_json::Value,
    /// The node's own local transform is identity (the axis change lives on the root only).
    pub identity_transform: bool,
    pub faces: Vec<[u32; 3]>,
    /// Keyframe times in seconds.
    pub times: Vec<f32>,
    pub interpolation: Interpolation,
    /// Positions at each keyframe: base plus weighted targets.
    pub frames: Vec<Vec<[f32; 3]>>,
    /// Normals at each keyframe, as blended (not re-normalized).
    pub normals: Vec<Vec<[f32; 3]>>,
    /// COLOR_0 as stored (linear RGB), when the mesh has it.
    pub colours: Option<Vec<[f32; 3]>>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct DecodedGlb {
    pub generator: Option<String>,
    pub animation_name: Option<String>,
    /// Local rotation (x, y, z, w) of each root node of the default scene.
    pub root_rotations: Vec<[f32; 4]>,
    pub garments: Vec<DecodedGarment>,
}

fn bad(message: impl Into<String>) -> ExportError {
    ExportError::Glb(message.into())
}

/// Decodes every mesh node of the default scene whose weights the first animation drives.
pub fn read_glb(bytes: &[u8]) -> Result<DecodedGlb, ExportError> {
    let gltf = gltf::Gltf::from_slice(bytes)?;
    let blob = gltf.blob.as_deref().ok_or_else(|| bad("no binary chunk"))?;
    let buffers = |buffer: gltf::Buffer<'_>| match buffer.source() {
        gltf::buffer::Source::Bin => Some(blob),
        gltf::buffer::Source::Uri(_) => None,
    };
    let scene = gltf
        .default_scene()
        .or_else(|| gltf.scenes().next())
        .ok_or_else(|| bad("no scene"))?;
    let animation = gltf.animations().next().ok_or_else(|| bad("no animation"))?;

    let mut garments = Vec::new();
    let mut stack: Vec<gltf::Node<'_>> = scene.nodes().collect();
    stack.reverse();
    while let Some(node) = stack.pop() {
        let mut children: Vec<_> = node.children().collect();
        children.reverse();
        stack.extend(children);
        let Some(mesh) = node.mesh() else { continue };
        let name = node.name().unwrap_or("").to_owned();
        let mut primitives = mesh.primitives();
        let (Some(primitive), None) = (primitives.next(), primitives.next()) else {
            return Err(bad(format!("node {name:?}: expected exactly one primitive")));
        };
        let reader = primitive.reader(buffers);
        let base: Vec<[f32; 3]> = reader
            .read_positions()
            .ok_or_else(|| bad(format!("node {name:?}: no POSITION")))?
            .collect();
        let base_normals: Vec<[f32; 3]> = reader
            .read_normals()
            .ok_or_else(|| bad(format!("node {name:?}: no NORMAL")))?
            .collect();
        let flat: Vec<u32> = reader
            .read_indices()
            .ok_or_else(|| bad(format!("node {name:?}: no indices")))?
            .into_u32()
            .collect();
        if !flat.len().is_multiple_of(3) {
            return Err(bad(format!("node {name:?}: index count is not a multiple of 3")));
        }
        let faces = flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        let mut targets = Vec::new();
        for (positions, normals, _) in reader.read_morph_targets() {
            let p: Vec<[f32; 3]> = positions
                .map(|it| it.collect())
                .unwrap_or_else(|| vec![[0.0; 3]; base.len()]);
            let n: Vec<[f32; 3]> = normals
                .map(|it| it.collect())
                .unwrap_or_else(|| vec![[0.0; 3]; base.len()]);
            if p.len() != base.len() || n.len() != base.len() {
                return Err(bad(format!(
                    "node {name:?}: a morph target's length differs from the base"
                )));
            }
            targets.push((p, n));
        }

        let channel = animation
            .channels()
            .find(|c| {
                c.target().node().index() == node.index()
                    && c.target().property() == Property::MorphTargetWeights
            })
            .ok_or_else(|| bad(format!("node {name:?}: no weights channel")))?;
        let channel_reader = channel.reader(buffers);
        let times: Vec<f32> = channel_reader
            .read_inputs()
            .ok_or_else(|| bad(format!("node {name:?}: no sampler input")))?
            .collect();
        let weights: Vec<f32> = match channel_reader.read_outputs() {
            Some(ReadOutputs::MorphTargetWeights(MorphTargetWeights::F32(it))) => it.collect(),
            _ => {
                return Err(bad(format!(
                    "node {name:?}: weights are not f32 morph target weights"
                )));
            }
        };
        if weights.len() != times.len() * targets.len() {
            return Err(bad(format!(
                "node {name:?}: {} weights for {} keyframes",
                weights.len(),
                times.len()
            )));
        }

        let mut frames = Vec::with_capacity(times.len());
        let mut normals = Vec::with_capacity(times.len());
        for key in 0..times.len() {
            let mut p = base.clone();
            let mut n = base_normals.clone();
            for (w, (tp, tn)) in weights[key * targets.len()..].iter().zip(&targets) {
                if *w == 0.0 {
                    continue;
                }
                for (dst, d) in p.iter_mut().zip(tp).chain(n.iter_mut().zip(tn)) {
                    for c in 0..3 {
                        dst[c] += w * d[c];
                    }
                }
            }
            frames.push(p);
            normals.push(n);
        }

        let (translation, rotation, scale) = node.transform().decomposed();
        garments.push(DecodedGarment {
            node_name: name,
            mesh_name: mesh.name().map(str::to_owned),
            extras: match node.extras() {
                Some(raw) => serde_json::from_str(raw.get()).map_err(|e| bad(e.to_string()))?,
                None => serde_json::Value::Null,
            },
            identity_transform: translation == [0.0; 3]
                && rotation == [0.0, 0.0, 0.0, 1.0]
                && scale == [1.0; 3],
            faces,
            times,
            interpolation: channel.sampler().interpolation(),
            frames,
            normals,
            colours: reader.read_colors(0).map(|c| c.into_rgb_f32().collect()),
        });
    }

    Ok(DecodedGlb {
        generator: gltf.document.as_json().asset.generator.clone(),
        animation_name: animation.name().map(str::to_owned),
        root_rotations: scene.nodes().map(|n| n.transform().decomposed().1).collect(),
        garments,
    })
}
