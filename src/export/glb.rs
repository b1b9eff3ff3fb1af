//! Binary glTF 2.0 writer: one morph-target-animated mesh per garment under a y-up root node, with the
//! garment's vertex colours as COLOR_0. The JSON is planned from sizes alone, so the binary chunk streams out.

use std::io::Write;

use rayon::prelude::*;
use serde_json::{Value, json};

use super::{BodyTrack, ExportError, GarmentTrack, Sequence, keyframe_times, unit_normals};
use crate::geometry::mesh::{points_bounds, sub};

const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;
const FLOAT: u32 = 5126;
const UNSIGNED_INT: u32 = 5125;
const GLB_MAGIC: u32 = 0x4654_6C67;
const CHUNK_JSON: u32 = 0x4E4F_534A;
const CHUNK_BIN: u32 = 0x004E_4942;

/// Name of the one animation; viewers list it, and the decoder looks for it.
pub const ANIMATION_NAME: &str = "garments";
/// Name of the body's node (and mesh) when the file carries it.
pub const BODY_NODE_NAME: &str = "body";
/// Name of the root node that turns our y-down axes into glTF's y-up.
pub const ROOT_NODE_NAME: &str = "recmv_opencv_to_gltf";
/// 180 degrees about x as an (x, y, z, w) quaternion: (x, y, z) -> (x, -y, -z), a proper rotation, so
/// counter-clockwise faces stay front faces.
pub const ROOT_ROTATION: [f32; 4] = [1.0, 0.0, 0.0, 0.0];

/// Writes every garment of `seq`, animated, as one .glb (the job's `result.glb`).
pub fn write_glb(seq: &Sequence, out: impl Write) -> Result<(), ExportError> {
    write_glb_with_body(seq, None, out)
}

/// [`write_glb`] with the posed body as one more animated node (`body`), so the garments are seen on the
/// person.
pub fn write_glb_with_body(
    seq: &Sequence,
    body: Option<&BodyTrack>,
    out: impl Write,
) -> Result<(), ExportError> {
    seq.validate()?;
    if let Some(b) = body {
        b.validate(seq.frame_count())?;
    }
    let mut parts: Vec<Part> = seq.garments.iter().map(Part::garment).collect();
    parts.extend(body.map(Part::body));
    write_selection(seq, &parts, out)
}

/// Writes garment `garment` of `seq` alone, animated, as a .glb (the job's `<garment>.glb`).
pub fn write_garment_glb(seq: &Sequence, garment: usize, out: impl Write) -> Result<(), ExportError> {
    seq.validate()?;
    if garment >= seq.garments.len() {
        return Err(ExportError::NoSuchGarment {
            index: garment,
            count: seq.garments.len(),
        });
    }
    write_selection(seq, &[Part::garment(&seq.garments[garment])], out)
}

/// One mesh of the file: a garment, or the body.
struct Part<'a> {
    name: &'a str,
    faces: &'a [[u32; 3]],
    frames: &'a [Vec<[f32; 3]>],
    colours: Option<&'a [[u8; 3]]>,
    node_name: String,
    /// The node's extras; the mesh's say what kind of part it is.
    node_extras: Value,
    mesh_kind: Value,
    material: usize,
}

/// Materials: garments (white, tinted by COLOR_0) and the body (a plain grey that leaves them in front).
const GARMENT_MATERIAL: usize = 0;
const BODY_MATERIAL: usize = 1;

impl<'a> Part<'a> {
    fn garment(track: &'a GarmentTrack) -> Self {
        Part {
            name: &track.name,
            faces: &track.faces,
            frames: &track.frames,
            colours: track.colours.as_deref(),
            node_name: node_name(track),
            node_extras: garment_extras(track, track.frames.len()),
            mesh_kind: json!({ "garment_type": track.garment_type.as_str() }),
            material: GARMENT_MATERIAL,
        }
    }

    fn body(body: &'a BodyTrack) -> Self {
        Part {
            name: BODY_NODE_NAME,
            faces: &body.faces,
            frames: &body.frames,
            colours: None,
            node_name: BODY_NODE_NAME.to_string(),
            node_extras: json!({ "name": BODY_NODE_NAME, "body": true, "frames": body.frames.len() }),
            mesh_kind: json!({ "body": true }),
            material: BODY_MATERIAL,
        }
    }
}

/// Byte ranges of the one buffer, handed out in the order the data is later streamed.
#[derive(Default)]
struct Plan {
    bin_len: u64,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Plan {
    fn accessor(&mut self, bytes: u64, target: Option<u32>, mut accessor: Value) -> usize {
        let mut view = json!({ "buffer": 0, "byteOffset": self.bin_len, "byteLength": bytes });
        if let Some(t) = target {
            view["target"] = json!(t);
        }
        accessor["bufferView"] = json!(self.views.len());
        self.views.push(view);
        // Every block is f32 or u32 data, so offsets stay 4-byte aligned as glTF requires.
        self.bin_len += bytes;
        self.accessors.push(accessor);
        self.accessors.len() - 1
    }

    fn vec3(&mut self, count: usize, bounds: Option<([f32; 3], [f32; 3])>) -> usize {
        let mut acc = json!({ "componentType": FLOAT, "count": count, "type": "VEC3" });
        if let Some((lo, hi)) = bounds {
            acc["min"] = f32s(&lo);
            acc["max"] = f32s(&hi);
        }
        self.accessor(12 * count as u64, Some(ARRAY_BUFFER), acc)
    }
}

/// JSON numbers that parse back to exactly these f32 values: widening to f64 first makes serde print the
/// f32's exact value, which the validator compares bit for bit against the data for min/max.
fn f32s(values: &[f32]) -> Value {
    Value::Array(values.iter().map(|&v| json!(v as f64)).collect())
}

/// A part's morph target `k`: position deltas against frame 0, which is the base.
fn position_deltas<'p>(track: &'p Part<'_>, k: usize) -> impl Iterator<Item = [f32; 3]> + 'p {
    track.frames[k]
        .iter()
        .zip(&track.frames[0])
        .map(|(&p, &b)| sub(p, b))
}

fn node_name(track: &GarmentTrack) -> String {
    let ty = track.garment_type.as_str();
    if track.name == ty {
        track.name.clone()
    } else {
        format!("{} ({ty})", track.name)
    }
}

fn garment_extras(track: &GarmentTrack, frames: usize) -> Value {
    let curves: Vec<&str> = track.garment_type.curves().iter().map(|c| c.as_str()).collect();
    json!({
        "name": track.name,
        "garment_type": track.garment_type.as_str(),
        "curves": curves,
        "frames": frames,
    })
}

fn write_selection(seq: &Sequence, selection: &[Part], mut out: impl Write) -> Result<(), ExportError> {
    let frames = seq.frame_count();
    let times = keyframe_times(seq.fps, frames)?;
    let mut plan = Plan::default();
    let mut meshes = Vec::new();
    let mut nodes = vec![json!({
        "name": ROOT_NODE_NAME,
        "rotation": ROOT_ROTATION.map(f64::from),
        "children": (1..=selection.len()).collect::<Vec<_>>(),
        "extras": { "axes": "children are in OpenCV world axes (x right, y down, z forward), metres" },
    })];
    let target_names: Vec<String> = (0..frames).map(|k| format!("frame_{k:06}")).collect();

    for track in selection {
        let v = track.frames[0].len();
        let indices = plan.accessor(
            12 * track.faces.len() as u64,
            Some(ELEMENT_ARRAY_BUFFER),
            json!({ "componentType": UNSIGNED_INT, "count": 3 * track.faces.len(), "type": "SCALAR" }),
        );
        let position = plan.vec3(v, Some(points_bounds(&track.frames[0])));
        let normal = plan.vec3(v, None);
        let colour = track.colours.map(|_| plan.vec3(v, None));
        // The validator requires exact bounds on every POSITION accessor, morph targets included.
        let bounds: Vec<([f32; 3], [f32; 3])> = (0..frames)
            .into_par_iter()
            .map(|k| delta_bounds(position_deltas(track, k)))
            .collect();
        let targets: Vec<Value> = bounds
            .into_iter()
            .map(|b| json!({ "POSITION": plan.vec3(v, Some(b)), "NORMAL": plan.vec3(v, None) }))
            .collect();
        let mut attributes = json!({ "POSITION": position, "NORMAL": normal });
        if let Some(c) = colour {
            attributes["COLOR_0"] = json!(c);
        }
        let mut extras = track.mesh_kind.clone();
        // three.js and Blender name morph targets from this.
        extras["targetNames"] = json!(target_names);
        meshes.push(json!({
            "name": track.name,
            "primitives": [{
                "attributes": attributes,
                "indices": indices,
                "material": track.material,
                "mode": 4,
                "targets": targets,
            }],
            "weights": vec![0.0; frames],
            "extras": extras,
        }));
        nodes.push(json!({
            "name": track.node_name,
            "mesh": meshes.len() - 1,
            "extras": track.node_extras,
        }));
    }

    let last_time = times[frames - 1];
    let input = plan.accessor(
        4 * frames as u64,
        None,
        json!({ "componentType": FLOAT, "count": frames, "type": "SCALAR",
                "min": f32s(&[0.0]), "max": f32s(&[last_time]) }),
    );
    // All garments share the timeline and the target count, so one one-hot weights track serves them all.
    let output = plan.accessor(
        4 * (frames as u64) * (frames as u64),
        None,
        json!({ "componentType": FLOAT, "count": frames * frames, "type": "SCALAR" }),
    );
    let samplers: Vec<Value> = selection
        .iter()
        .map(|_| json!({ "input": input, "output": output, "interpolation": "STEP" }))
        .collect();
    let channels: Vec<Value> = (0..selection.len())
        .map(|i| json!({ "sampler": i, "target": { "node": i + 1, "path": "weights" } }))
        .collect();

    let root = json!({
        "asset": { "version": "2.0", "generator": "recmv" },
        "scene": 0,
        "scenes": [{ "name": "recmv", "nodes": [0] }],
        "nodes": nodes,
        "meshes": meshes,
        "materials": materials(selection),
        "animations": [{
            "name": ANIMATION_NAME,
            "samplers": samplers,
            "channels": channels,
            "extras": { "fps": seq.fps as f64, "frames": frames },
        }],
        "accessors": plan.accessors,
        "bufferViews": plan.views,
        "buffers": [{ "byteLength": plan.bin_len }],
    });
    let mut json_bytes = serde_json::to_vec(&root).map_err(|e| ExportError::Glb(e.to_string()))?;
    while !json_bytes.len().is_multiple_of(4) {
        json_bytes.push(b' ');
    }
    let total = 12 + 8 + json_bytes.len() as u64 + 8 + plan.bin_len;
    if total > u32::MAX as u64 {
        return Err(ExportError::TooLarge { bytes: total });
    }

    let mut header = Vec::with_capacity(20);
    for word in [GLB_MAGIC, 2, total as u32, json_bytes.len() as u32, CHUNK_JSON] {
        header.extend_from_slice(&word.to_le_bytes());
    }
    out.write_all(&header)?;
    out.write_all(&json_bytes)?;
    out.write_all(&(plan.bin_len as u32).to_le_bytes())?;
    out.write_all(&CHUNK_BIN.to_le_bytes())?;

    // Same order as the plan: per garment indices, base, then (position, normal) per target.
    let mut written = 0u64;
    for track in selection {
        let mut buf = Vec::with_capacity(12 * track.faces.len().max(2 * track.frames[0].len()));
        track
            .faces
            .iter()
            .flatten()
            .for_each(|i| buf.extend_from_slice(&i.to_le_bytes()));
        push_vec3s(&mut buf, track.frames[0].iter().copied());
        let base_normals = unit_normals(&track.frames[0], track.faces);
        push_vec3s(&mut buf, base_normals.iter().copied());
        if let Some(colours) = track.colours {
            push_vec3s(&mut buf, colours.iter().map(|c| c.map(srgb_to_linear)));
        }
        written += buf.len() as u64;
        out.write_all(&buf)?;
        // Batches bound memory to a few frames per thread while keeping every core busy.
        let batch = 4 * rayon::current_num_threads().max(1);
        for start in (0..frames).step_by(batch) {
            let blocks: Vec<Vec<u8>> = (start..(start + batch).min(frames))
                .into_par_iter()
                .map(|k| target_bytes(track, k, &base_normals))
                .collect();
            for block in blocks {
                written += block.len() as u64;
                out.write_all(&block)?;
            }
        }
    }
    let mut buf = Vec::with_capacity(4 * frames);
    times.iter().for_each(|t| buf.extend_from_slice(&t.to_le_bytes()));
    out.write_all(&buf)?;
    written += buf.len() as u64;
    let mut row = vec![0u8; 4 * frames];
    for k in 0..frames {
        row[4 * k..4 * k + 4].copy_from_slice(&1.0f32.to_le_bytes());
        out.write_all(&row)?;
        row[4 * k..4 * k + 4].fill(0);
        written += row.len() as u64;
    }
    if written != plan.bin_len {
        // Unreachable unless the plan and the streaming above drift apart; a wrong file is worse than none.
        return Err(ExportError::Glb(format!(
            "wrote {written} bytes, planned {}",
            plan.bin_len
        )));
    }
    out.flush()?;
    Ok(())
}

/// The garments' material and, when the body is written, the body's: each index `Part::material` names.
fn materials(parts: &[Part]) -> Value {
    // Garments are open: their inside shows through cuffs and hems, so both sides are drawn. COLOR_0
    // multiplies the white base colour; cloth is matte.
    let mut list = vec![json!({
        "name": "garment",
        "doubleSided": true,
        "pbrMetallicRoughness": { "baseColorFactor": [1.0, 1.0, 1.0, 1.0], "metallicFactor": 0.0,
                                  "roughnessFactor": 0.9 },
    })];
    // The validator reports a material no mesh uses, so the body's is written only with the body.
    if parts.iter().any(|p| p.material == BODY_MATERIAL) {
        list.push(json!({
            "name": "body",
            "pbrMetallicRoughness": { "baseColorFactor": [0.55, 0.55, 0.58, 1.0], "metallicFactor": 0.0,
                                      "roughnessFactor": 0.8 },
        }));
    }
    Value::Array(list)
}

/// glTF's COLOR_0 is linear; video pixels are sRGB-encoded (IEC 61966-2-1's curve).
fn srgb_to_linear(c: u8) -> f32 {
    let c = c as f32 / 255.0;
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

fn delta_bounds(deltas: impl Iterator<Item = [f32; 3]>) -> ([f32; 3], [f32; 3]) {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for d in deltas {
        for c in 0..3 {
            lo[c] = lo[c].min(d[c]);
            hi[c] = hi[c].max(d[c]);
        }
    }
    (lo, hi)
}

fn target_bytes(track: &Part, k: usize, base_normals: &[[f32; 3]]) -> Vec<u8> {
    let mut buf = Vec::with_capacity(24 * track.frames[k].len());
    push_vec3s(&mut buf, position_deltas(track, k));
    let normals = unit_normals(&track.frames[k], track.faces);
    push_vec3s(
        &mut buf,
        normals.iter().zip(base_normals).map(|(&n, &b)| sub(n, b)),
    );
    buf
}

fn push_vec3s(buf: &mut Vec<u8>, points: impl Iterator<Item = [f32; 3]>) {
    for p in points {
        for c in p {
            buf.extend_from_slice(&c.to_le_bytes());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::garment::GarmentType;

    fn tiny() -> Sequence {
        let canonical = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        let frames = (0..3)
            .map(|k| canonical.iter().map(|p| [p[0], p[1], k as f32]).collect())
            .collect();
        Sequence {
            fps: 10.0,
            garments: vec![GarmentTrack {
                name: "skirt".into(),
                garment_type: GarmentType::Skirt,
                faces: vec![[0, 1, 2]],
                canonical,
                frames,
                colours: None,
            }],
        }
    }

    fn word(bytes: &[u8], at: usize) -> u32 {
        u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap())
    }

    #[test]
    fn glb_container_is_well_formed() {
        let mut out = Vec::new();
        write_glb(&tiny(), &mut out).unwrap();
        assert_eq!(word(&out, 0), GLB_MAGIC);
        assert_eq!(word(&out, 4), 2);
        assert_eq!(word(&out, 8) as usize, out.len());
        let json_len = word(&out, 12) as usize;
        assert_eq!(json_len % 4, 0);
        assert_eq!(word(&out, 16), CHUNK_JSON);
        let bin_at = 20 + json_len;
        let bin_len = word(&out, bin_at) as usize;
        assert_eq!(word(&out, bin_at + 4), CHUNK_BIN);
        assert_eq!(bin_at + 8 + bin_len, out.len());
        // 1 face (12) + base positions and normals (2 * 36) + 3 targets (3 * 72) + times (12) + weights (36)
        assert_eq!(bin_len, 12 + 72 + 216 + 12 + 36);
        let json: Value = serde_json::from_slice(&out[20..bin_at]).unwrap();
        assert_eq!(json["asset"]["generator"], "recmv");
        assert_eq!(json["buffers"][0]["byteLength"], bin_len);
        assert_eq!(json["nodes"][1]["name"], "skirt");
        assert_eq!(json["meshes"][0]["extras"]["targetNames"][2], "frame_000002");
        // Target 2 moves every vertex by +2 in z: its bounds say so exactly.
        let target = json["meshes"][0]["primitives"][0]["targets"][2]["POSITION"]
            .as_u64()
            .unwrap() as usize;
        assert_eq!(json["accessors"][target]["min"], json!([0.0, 0.0, 2.0]));
        assert_eq!(json["accessors"][target]["max"], json!([0.0, 0.0, 2.0]));
    }

    #[test]
    fn colours_are_a_linear_color_0_after_the_normals() {
        let mut seq = tiny();
        seq.garments[0].colours = Some(vec![[255, 0, 0], [0, 0, 0], [188, 188, 188]]);
        let mut out = Vec::new();
        write_glb(&seq, &mut out).unwrap();
        let json_len = word(&out, 12) as usize;
        let json: Value = serde_json::from_slice(&out[20..20 + json_len]).unwrap();
        let prim = &json["meshes"][0]["primitives"][0];
        let acc = &json["accessors"][prim["attributes"]["COLOR_0"].as_u64().unwrap() as usize];
        assert_eq!(acc["type"], "VEC3");
        assert_eq!(acc["count"], 3);
        assert_eq!(
            json["materials"][prim["material"].as_u64().unwrap() as usize]["doubleSided"],
            true
        );
        let view = &json["bufferViews"][acc["bufferView"].as_u64().unwrap() as usize];
        // Indices (12 bytes), positions and normals (36 each) come first.
        assert_eq!(view["byteOffset"], 12 + 36 + 36);
        let bin = 20 + json_len + 8 + 84;
        let f = |i: usize| f32::from_le_bytes(out[bin + 4 * i..bin + 4 * i + 4].try_into().unwrap());
        assert_eq!([f(0), f(1), f(2)], [1.0, 0.0, 0.0]);
        assert_eq!(f(3), 0.0);
        // sRGB 188 is linear 0.5 (0.5029): the transfer curve, not a division by 255.
        assert!((f(6) - 0.5029).abs() < 1e-3, "{}", f(6));
    }

    #[test]
    fn node_names_carry_the_type() {
        let mut seq = tiny();
        assert_eq!(node_name(&seq.garments[0]), "skirt");
        seq.garments[0].name = "skirt-2".into();
        assert_eq!(node_name(&seq.garments[0]), "skirt-2 (skirt)");
    }

    #[test]
    fn garment_index_out_of_range_is_an_error() {
        let err = write_garment_glb(&tiny(), 1, Vec::new()).unwrap_err();
        assert!(matches!(err, ExportError::NoSuchGarment { index: 1, count: 1 }));
    }
}
