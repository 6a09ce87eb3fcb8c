//! glTF 2.0 export of clips (MOTION.md §11): a skinned joint hierarchy, an optional proxy mesh
//! and keyframe animations, as `.glb` or as `.gltf` with an embedded base64 buffer.
//!
//! Conventions: right-handed, +Y up, metres (a [`Clip`] already is); rotations are unit
//! quaternions written (x, y, z, w); sampler input is seconds `k·frame_time`; interpolation is
//! LINEAR. Everything is little-endian f32 (u16/u32 for indices and joint indices), every
//! buffer view starts on a 4-byte boundary, and the GLB chunks are padded (JSON with spaces, BIN
//! with zeros).
//!
//! Structure of one skeleton instance:
//! * one node per joint, named verbatim, children following the hierarchy, `translation` = the
//!   rest offset, `rotation` = identity (the rest pose is the bind pose); optionally End Sites as
//!   leaf nodes `<joint>_end`;
//! * a skin listing the joint nodes parents first (End Site nodes after all joints), `skeleton`
//!   = the root joint, inverse bind matrices = inverse rest world transforms (a translation by
//!   −p_rest, column-major MAT4);
//! * with [`ExportOptions::mesh`], a proxy mesh on a separate node at the scene root (identity
//!   transform): one box per bone, every vertex weighted 1.0 to the bone's joint.
//!
//! Node names are kept unique after three.js's sanitizing (whitespace → `_`, `[ ] . : /`
//! removed): a name that would collide gets a `_<k>` suffix and keeps the original in
//! `extras.name`.
//!
//! [`Arrangement`] picks how several clips share a file: one skeleton with one animation per
//! clip (samples), or one skeleton instance per clip in one scene, all driven by one animation
//! (a crowd).

use crate::error::{Error, Result};
use crate::fk;
use crate::motion::Clip;
use crate::skeleton::Skeleton;
use glam::{DQuat, DVec3};
use gltf_json as json;
use json::validation::{Checked::Valid, USize64};
use std::collections::{BTreeMap, HashSet};
use std::path::Path;

/// A non-root joint whose translation deviates from its rest offset by more than this (metres)
/// gets a translation channel; the root always does. About f32 resolution at 1 m, far below the
/// representation's 1e-5 m, so that the file reproduces the clip's FK exactly (sub-threshold
/// deviations add up along long chains, e.g. MakeHuman's delta-mode toes).
const TRANSLATION_THRESHOLD_M: f64 = 1e-7;

/// One clip to export.
#[derive(Clone, Debug)]
pub struct ExportClip<'a> {
    /// The motion (metres, Y-up).
    pub clip: &'a Clip,
    /// Animation name (samples) or instance name (crowd), e.g. `sample_00`.
    pub name: String,
    /// Displacement of this clip in the scene, metres: added to the root translation
    /// ([`Arrangement::Animations`]) or the translation of the instance's parent node
    /// ([`Arrangement::Crowd`]).
    pub root_offset: DVec3,
}

/// How several clips share one file.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Arrangement {
    /// One skeleton (all clips must have the same one) and one animation per clip.
    #[default]
    Animations,
    /// One skeleton instance per clip, each under a parent node named after the clip, with joint
    /// nodes named `<clip>_<joint>` (the verbatim joint name is kept in `extras.joint`); one
    /// animation named `crowd` drives them all.
    Crowd,
}

/// Export options.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ExportOptions {
    /// Write the proxy box mesh (needed for `node.skin` to be valid; importers vary without it).
    pub mesh: bool,
    /// Write End Sites as leaf nodes `<joint>_end` listed in the skin.
    pub end_sites: bool,
    /// Samples or crowd.
    pub arrangement: Arrangement,
}

impl Default for ExportOptions {
    fn default() -> Self {
        ExportOptions {
            mesh: true,
            end_sites: true,
            arrangement: Arrangement::Animations,
        }
    }
}

fn invalid(message: impl Into<String>) -> Error {
    Error::Invalid {
        field: "glTF export".into(),
        message: message.into(),
    }
}

/// The node name three.js's `PropertyBinding.sanitizeNodeName` makes of `name`.
pub fn sanitize_node_name(name: &str) -> String {
    name.chars()
        .filter(|c| !matches!(c, '[' | ']' | '.' | ':' | '/'))
        .map(|c| if c.is_whitespace() { '_' } else { c })
        .collect()
}

/// Hands out node names that stay unique after sanitizing.
#[derive(Default)]
struct NameRegistry {
    used: HashSet<String>,
}

impl NameRegistry {
    /// `wanted` if its sanitized form is free, else `wanted_<k>` for the smallest free k.
    fn claim(&mut self, wanted: &str) -> String {
        if self.used.insert(sanitize_node_name(wanted)) {
            return wanted.to_string();
        }
        let mut k = 1;
        loop {
            let candidate = format!("{wanted}_{k}");
            if self.used.insert(sanitize_node_name(&candidate)) {
                return candidate;
            }
            k += 1;
        }
    }
}

/// `extras` holding a JSON object of string fields.
fn extras(fields: &[(&str, &str)]) -> Result<json::Extras> {
    let map: serde_json::Map<String, serde_json::Value> = fields
        .iter()
        .map(|(k, v)| ((*k).to_string(), serde_json::Value::from(*v)))
        .collect();
    let text = serde_json::to_string(&map).map_err(|e| invalid(e.to_string()))?;
    let raw = json::extras::RawValue::from_string(text).map_err(|e| invalid(e.to_string()))?;
    Ok(Some(raw))
}

/// The glTF document and its binary buffer under construction.
struct Builder {
    root: json::Root,
    bin: Vec<u8>,
}

/// Component and element type of an accessor.
#[derive(Clone, Copy)]
enum Kind {
    F32(json::accessor::Type),
    U16(json::accessor::Type),
    U32(json::accessor::Type),
}

impl Builder {
    fn new() -> Builder {
        let mut root = json::Root::default();
        root.asset.generator = Some(format!("sinmdm {}", env!("CARGO_PKG_VERSION")));
        Builder {
            root,
            bin: Vec::new(),
        }
    }

    /// Appends raw bytes as a new buffer view starting on a 4-byte boundary.
    fn view(
        &mut self,
        bytes: &[u8],
        target: Option<json::buffer::Target>,
    ) -> json::Index<json::buffer::View> {
        pad_to_4(&mut self.bin, 0);
        let offset = self.bin.len();
        self.bin.extend_from_slice(bytes);
        self.root.push(json::buffer::View {
            buffer: json::Index::new(0),
            byte_length: USize64::from(bytes.len()),
            byte_offset: Some(USize64::from(offset)),
            byte_stride: None,
            name: None,
            target: target.map(Valid),
            extensions: None,
            extras: Default::default(),
        })
    }

    /// Appends an accessor over `count` elements of `bytes`; `min_max` (per component) when the
    /// spec requires or recommends it.
    fn accessor(
        &mut self,
        bytes: &[u8],
        count: usize,
        kind: Kind,
        min_max: Option<(Vec<f32>, Vec<f32>)>,
        target: Option<json::buffer::Target>,
    ) -> json::Index<json::Accessor> {
        use json::accessor::ComponentType as C;
        let (component, type_) = match kind {
            Kind::F32(t) => (C::F32, t),
            Kind::U16(t) => (C::U16, t),
            Kind::U32(t) => (C::U32, t),
        };
        let view = self.view(bytes, target);
        let (min, max) = match min_max {
            Some((lo, hi)) => (Some(json::Value::from(lo)), Some(json::Value::from(hi))),
            None => (None, None),
        };
        self.root.push(json::Accessor {
            buffer_view: Some(view),
            byte_offset: None,
            count: USize64::from(count),
            component_type: Valid(json::accessor::GenericComponentType(component)),
            extensions: None,
            extras: Default::default(),
            type_: Valid(type_),
            min,
            max,
            name: None,
            normalized: false,
            sparse: None,
        })
    }

    /// An f32 accessor of `width`-component elements, with min/max when asked.
    fn floats(
        &mut self,
        values: &[f32],
        type_: json::accessor::Type,
        width: usize,
        with_bounds: bool,
        target: Option<json::buffer::Target>,
    ) -> json::Index<json::Accessor> {
        let bounds = with_bounds.then(|| bounds(values, width));
        self.accessor(
            bytemuck::cast_slice(values),
            values.len() / width,
            Kind::F32(type_),
            bounds,
            target,
        )
    }
}

/// Appends `fill` bytes until the length is a multiple of 4.
fn pad_to_4(bytes: &mut Vec<u8>, fill: u8) {
    bytes.resize(bytes.len().next_multiple_of(4), fill);
}

/// Per-component min and max of interleaved `width`-wide elements.
fn bounds(values: &[f32], width: usize) -> (Vec<f32>, Vec<f32>) {
    let mut lo = vec![f32::INFINITY; width];
    let mut hi = vec![f32::NEG_INFINITY; width];
    for chunk in values.chunks_exact(width) {
        for (k, &v) in chunk.iter().enumerate() {
            lo[k] = lo[k].min(v);
            hi[k] = hi[k].max(v);
        }
    }
    (lo, hi)
}

/// Node indices of one skeleton instance.
struct Instance {
    /// Node of each joint.
    joint_nodes: Vec<json::Index<json::Node>>,
    /// Nodes to put at the scene root.
    scene_nodes: Vec<json::Index<json::Node>>,
}

/// Builds the nodes, skin and (optionally) mesh of one skeleton instance. `prefix` is prepended
/// to joint node names (crowds); `parent` is an extra non-joint node holding `offset`.
fn add_instance(
    b: &mut Builder,
    names: &mut NameRegistry,
    skeleton: &Skeleton,
    opts: &ExportOptions,
    prefix: Option<&str>,
    offset: DVec3,
) -> Result<Instance> {
    let n = skeleton.len();
    let rest_world = fk::world_pose(skeleton, &fk::rest_pose(skeleton));
    let first_node = b.root.nodes.len() as u32;
    // Joint nodes first, in file order, so node index = first_node + joint index.
    let mut joint_names = Vec::with_capacity(n);
    for joint in skeleton.joints() {
        let wanted = match prefix {
            Some(p) => format!("{p}_{}", joint.name),
            None => joint.name.clone(),
        };
        joint_names.push(names.claim(&wanted));
    }
    // End Site nodes: (joint, offset, name).
    let mut end_nodes: Vec<(usize, DVec3, String)> = Vec::new();
    if opts.end_sites {
        for (j, joint) in skeleton.joints().iter().enumerate() {
            for (k, &e) in joint.end_sites.iter().enumerate() {
                let base = &joint_names[j];
                let wanted = if k == 0 {
                    format!("{base}_end")
                } else {
                    format!("{base}_end{k}")
                };
                end_nodes.push((j, e, names.claim(&wanted)));
            }
        }
    }
    let end_first = first_node + n as u32;
    for (j, joint) in skeleton.joints().iter().enumerate() {
        let mut children: Vec<json::Index<json::Node>> = skeleton
            .children(j)
            .map(|c| json::Index::new(first_node + c as u32))
            .collect();
        children.extend(
            end_nodes
                .iter()
                .enumerate()
                .filter(|(_, (ej, _, _))| *ej == j)
                .map(|(i, _)| json::Index::new(end_first + i as u32)),
        );
        let name = joint_names[j].clone();
        let extras = if name != joint.name {
            extras(&[("joint", &joint.name)])?
        } else {
            None
        };
        b.root.push(json::Node {
            children: (!children.is_empty()).then_some(children),
            name: Some(name),
            translation: Some(joint.offset.as_vec3().to_array()),
            rotation: Some(json::scene::UnitQuaternion([0.0, 0.0, 0.0, 1.0])),
            extras,
            ..Default::default()
        });
    }
    for (j, e, name) in &end_nodes {
        let extras = extras(&[("end_site_of", &skeleton.joint(*j).name)])?;
        b.root.push(json::Node {
            name: Some(name.clone()),
            translation: Some(e.as_vec3().to_array()),
            extras,
            ..Default::default()
        });
    }
    let joint_nodes: Vec<json::Index<json::Node>> = (0..n)
        .map(|j| json::Index::new(first_node + j as u32))
        .collect();

    let mut scene_nodes = Vec::new();
    let root_joint = joint_nodes[0];
    match prefix {
        Some(p) => {
            let name = names.claim(p);
            scene_nodes.push(b.root.push(json::Node {
                name: Some(name),
                children: Some(vec![root_joint]),
                translation: Some(offset.as_vec3().to_array()),
                ..Default::default()
            }));
        }
        None => scene_nodes.push(root_joint),
    }

    if opts.mesh {
        // Skin joints: joints, then End Sites; rest world positions of each.
        let mut skin_joints = joint_nodes.clone();
        let mut skin_rest: Vec<DVec3> = rest_world.positions.clone();
        for (i, (j, e, _)) in end_nodes.iter().enumerate() {
            skin_joints.push(json::Index::new(end_first + i as u32));
            skin_rest.push(rest_world.positions[*j] + *e);
        }
        if skin_joints.len() > usize::from(u16::MAX) {
            return Err(invalid(format!(
                "{} skin joints exceed the 65535 that JOINTS_0 (unsigned short) can index",
                skin_joints.len()
            )));
        }
        let ibm: Vec<f32> = skin_rest
            .iter()
            .flat_map(|p| {
                let t = (-*p).as_vec3();
                [
                    1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, t.x, t.y, t.z, 1.0,
                ]
            })
            .collect();
        let ibm = b.floats(&ibm, json::accessor::Type::Mat4, 16, false, None);
        let skin_name = names.claim(&format!(
            "{}skin",
            prefix.map_or(String::new(), |p| format!("{p}_"))
        ));
        let skin = b.root.push(json::Skin {
            extensions: None,
            extras: Default::default(),
            inverse_bind_matrices: Some(ibm),
            joints: skin_joints,
            name: Some(skin_name.clone()),
            skeleton: Some(root_joint),
        });
        let mesh = add_proxy_mesh(b, skeleton, &rest_world.positions)?;
        let mesh_node_name = names.claim(&format!("{skin_name}_mesh"));
        scene_nodes.push(b.root.push(json::Node {
            name: Some(mesh_node_name),
            mesh: Some(mesh),
            skin: Some(skin),
            ..Default::default()
        }));
    }
    Ok(Instance {
        joint_nodes,
        scene_nodes,
    })
}

/// Geometry buffers of the proxy mesh.
#[derive(Default)]
struct MeshData {
    positions: Vec<f32>,
    normals: Vec<f32>,
    joints: Vec<u16>,
    weights: Vec<f32>,
    indices: Vec<u32>,
}

impl MeshData {
    /// An oriented box: centre `c`, orthonormal right-handed axes, half extents; every vertex
    /// weighted 1.0 to skin joint `joint`.
    fn add_box(&mut self, c: DVec3, axes: [DVec3; 3], half: [f64; 3], joint: u16) {
        // Each face: normal axis k with sign s, spanned by (e1, e2) with e1 × e2 = s·axis_k.
        for k in 0..3 {
            let (a1, a2) = ((k + 1) % 3, (k + 2) % 3);
            for s in [1.0, -1.0] {
                let n = axes[k] * s;
                let (e1, e2) = if s > 0.0 {
                    (axes[a1] * half[a1], axes[a2] * half[a2])
                } else {
                    (axes[a2] * half[a2], axes[a1] * half[a1])
                };
                let centre = c + n * half[k];
                let base = (self.positions.len() / 3) as u32;
                for (u, v) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                    let p = centre + e1 * u + e2 * v;
                    self.positions.extend(p.as_vec3().to_array());
                    self.normals.extend(n.as_vec3().to_array());
                    self.joints.extend([joint, 0, 0, 0]);
                    self.weights.extend([1.0, 0.0, 0.0, 0.0]);
                }
                self.indices
                    .extend([base, base + 1, base + 2, base, base + 2, base + 3]);
            }
        }
    }
}

/// A right-handed orthonormal basis whose first axis is `d` (unit).
fn basis(d: DVec3) -> [DVec3; 3] {
    let reference = if d.x.abs() < 0.9 { DVec3::X } else { DVec3::Y };
    let u = reference.cross(d).normalize();
    let v = d.cross(u);
    [d, u, v]
}

/// One box per bone (joint → child, joint → End Site), weighted to the joint; a small cube on
/// leaves without a bone. Box thickness scales with bone length, bounded by the body height.
fn add_proxy_mesh(
    b: &mut Builder,
    skeleton: &Skeleton,
    rest: &[DVec3],
) -> Result<json::Index<json::Mesh>> {
    let height = {
        let h = crate::units::skeleton_height(skeleton);
        if h.is_finite() && h > 1e-9 { h } else { 1.0 }
    };
    let mut mesh = MeshData::default();
    for (j, joint) in skeleton.joints().iter().enumerate() {
        let targets: Vec<DVec3> = skeleton
            .children(j)
            .map(|c| rest[c])
            .chain(joint.end_sites.iter().map(|e| rest[j] + *e))
            .collect();
        let mut emitted = false;
        for t in targets {
            let seg = t - rest[j];
            let len = seg.length();
            if len < 1e-9 * height {
                continue;
            }
            let w = (0.1 * len).clamp(0.004 * height, 0.025 * height);
            mesh.add_box(
                (rest[j] + t) * 0.5,
                basis(seg / len),
                [0.5 * len, w, w],
                j as u16,
            );
            emitted = true;
        }
        if !emitted && skeleton.is_leaf(j) {
            let w = 0.01 * height;
            mesh.add_box(rest[j], [DVec3::X, DVec3::Y, DVec3::Z], [w; 3], j as u16);
        }
    }
    if mesh.positions.is_empty() {
        // A skeleton of coincident joints: one cube on the root keeps the mesh valid.
        mesh.add_box(
            rest[0],
            [DVec3::X, DVec3::Y, DVec3::Z],
            [0.01 * height; 3],
            0,
        );
    }
    use json::accessor::Type;
    use json::buffer::Target;
    let vertex_count = mesh.positions.len() / 3;
    let position = b.floats(
        &mesh.positions,
        Type::Vec3,
        3,
        true,
        Some(Target::ArrayBuffer),
    );
    let normal = b.floats(
        &mesh.normals,
        Type::Vec3,
        3,
        false,
        Some(Target::ArrayBuffer),
    );
    let joints = b.accessor(
        bytemuck::cast_slice(&mesh.joints),
        vertex_count,
        Kind::U16(Type::Vec4),
        None,
        Some(Target::ArrayBuffer),
    );
    let weights = b.floats(
        &mesh.weights,
        Type::Vec4,
        4,
        false,
        Some(Target::ArrayBuffer),
    );
    // u16 indices unless a vertex index would reach 65535 (reserved as primitive restart).
    let indices = if vertex_count < usize::from(u16::MAX) {
        let idx: Vec<u16> = mesh.indices.iter().map(|&i| i as u16).collect();
        b.accessor(
            bytemuck::cast_slice(&idx),
            idx.len(),
            Kind::U16(Type::Scalar),
            None,
            Some(Target::ElementArrayBuffer),
        )
    } else {
        b.accessor(
            bytemuck::cast_slice(&mesh.indices),
            mesh.indices.len(),
            Kind::U32(Type::Scalar),
            None,
            Some(Target::ElementArrayBuffer),
        )
    };
    let mut attributes = BTreeMap::new();
    attributes.insert(Valid(json::mesh::Semantic::Positions), position);
    attributes.insert(Valid(json::mesh::Semantic::Normals), normal);
    attributes.insert(Valid(json::mesh::Semantic::Joints(0)), joints);
    attributes.insert(Valid(json::mesh::Semantic::Weights(0)), weights);
    Ok(b.root.push(json::Mesh {
        extensions: None,
        extras: Default::default(),
        name: Some("proxy".into()),
        primitives: vec![json::mesh::Primitive {
            attributes,
            extensions: None,
            extras: Default::default(),
            indices: Some(indices),
            material: None,
            mode: Valid(json::mesh::Mode::Triangles),
            targets: None,
        }],
        weights: None,
    }))
}

/// Joints whose translation needs a channel in any of the clips: the root, and non-root joints
/// whose translation leaves the rest offset by more than 1e-7 m.
fn translated_joints(skeleton: &Skeleton, clips: &[&Clip]) -> Vec<bool> {
    (0..skeleton.len())
        .map(|j| {
            j == 0
                || clips.iter().any(|c| {
                    c.poses.iter().any(|p| {
                        (p.translations[j] - skeleton.joint(j).offset)
                            .abs()
                            .max_element()
                            > TRANSLATION_THRESHOLD_M
                    })
                })
        })
        .collect()
}

/// Adds the samplers and channels of one clip driving `nodes` (node of each joint) to an
/// animation. `root_shift` is added to the root translation.
fn add_clip_channels(
    b: &mut Builder,
    anim: &mut json::Animation,
    clip: &Clip,
    nodes: &[json::Index<json::Node>],
    translated: &[bool],
    root_shift: DVec3,
) {
    use json::accessor::Type;
    let frames = clip.frame_count();
    let times: Vec<f32> = (0..frames)
        .map(|k| (k as f64 * clip.frame_time) as f32)
        .collect();
    let input = b.floats(&times, Type::Scalar, 1, true, None);
    for (j, &node) in nodes.iter().enumerate() {
        // Rotations: normalized, hemisphere-continuous, (x, y, z, w).
        let mut prev: Option<DQuat> = None;
        let mut values = Vec::with_capacity(4 * frames);
        for pose in &clip.poses {
            let mut q = pose.rotations[j].normalize();
            if let Some(p) = prev
                && q.dot(p) < 0.0
            {
                q = -q;
            }
            prev = Some(q);
            values.extend(q.as_quat().normalize().to_array());
        }
        let output = b.floats(&values, Type::Vec4, 4, false, None);
        push_channel(
            anim,
            input,
            output,
            node,
            json::animation::Property::Rotation,
        );
        if translated[j] {
            let shift = if j == 0 { root_shift } else { DVec3::ZERO };
            let values: Vec<f32> = clip
                .poses
                .iter()
                .flat_map(|p| (p.translations[j] + shift).as_vec3().to_array())
                .collect();
            let output = b.floats(&values, Type::Vec3, 3, false, None);
            push_channel(
                anim,
                input,
                output,
                node,
                json::animation::Property::Translation,
            );
        }
    }
}

/// Adds a LINEAR sampler and the channel that targets `node`'s `path` with it.
fn push_channel(
    anim: &mut json::Animation,
    input: json::Index<json::Accessor>,
    output: json::Index<json::Accessor>,
    node: json::Index<json::Node>,
    path: json::animation::Property,
) {
    let sampler = json::Index::new(anim.samplers.len() as u32);
    anim.samplers.push(json::animation::Sampler {
        extensions: None,
        extras: Default::default(),
        input,
        interpolation: Valid(json::animation::Interpolation::Linear),
        output,
    });
    anim.channels.push(json::animation::Channel {
        sampler,
        target: json::animation::Target {
            extensions: None,
            extras: Default::default(),
            node,
            path: Valid(path),
        },
        extensions: None,
        extras: Default::default(),
    });
}

/// An empty animation named `name`.
fn new_animation(name: &str) -> json::Animation {
    json::Animation {
        extensions: None,
        extras: Default::default(),
        channels: Vec::new(),
        name: Some(name.to_string()),
        samplers: Vec::new(),
    }
}

/// Checks a clip's shape against its skeleton.
/// A vector in scientific notation, for messages about out-of-range values.
fn sci(v: DVec3) -> String {
    format!("({:e}, {:e}, {:e})", v.x, v.y, v.z)
}

fn check_clip(c: &ExportClip) -> Result<()> {
    let n = c.clip.skeleton.len();
    if c.clip.poses.is_empty() {
        return Err(invalid(format!("clip '{}' has no frames", c.name)));
    }
    if !(c.clip.frame_time.is_finite() && c.clip.frame_time > 0.0) {
        return Err(invalid(format!(
            "clip '{}' has frame time {}, expected a positive number",
            c.name, c.clip.frame_time
        )));
    }
    // glTF stores 32-bit floats: a value past f32's range would be written as inf, or as
    // JSON null in a node or an accessor's bounds (an invalid file).
    let fits = |v: DVec3| v.as_vec3().is_finite();
    let skeleton = &c.clip.skeleton;
    let rest = fk::world_pose(skeleton, &fk::rest_pose(skeleton));
    for (joint, &at) in skeleton.joints().iter().zip(&rest.positions) {
        let ends_fit = joint.end_sites.iter().all(|&e| fits(e) && fits(at + e));
        if !fits(joint.offset) || !fits(at) || !ends_fit {
            return Err(invalid(format!(
                "clip '{}' joint '{}': offset {} (or an End Site's) does not fit a 32-bit float \
                 (glTF's type); check the unit scale",
                c.name,
                joint.name,
                sci(joint.offset)
            )));
        }
    }
    if !((c.clip.poses.len() as f64 * c.clip.frame_time) as f32).is_finite() {
        return Err(invalid(format!(
            "clip '{}': {} frames of {} s do not fit a 32-bit float",
            c.name,
            c.clip.poses.len(),
            c.clip.frame_time
        )));
    }
    for (f, p) in c.clip.poses.iter().enumerate() {
        if p.rotations.len() != n || p.translations.len() != n {
            return Err(invalid(format!(
                "clip '{}' frame {f} does not have one transform per joint",
                c.name
            )));
        }
        if let Some(j) = (0..n).find(|&j| !p.rotations[j].is_finite() || !fits(p.translations[j])) {
            return Err(invalid(format!(
                "clip '{}' frame {f} joint '{}': translation {} / rotation {} is not finite in \
                 32-bit floats (glTF's type); check the unit scale",
                c.name,
                skeleton.joints()[j].name,
                sci(p.translations[j]),
                p.rotations[j]
            )));
        }
    }
    Ok(())
}

/// Builds the glTF document and its binary buffer (not yet attached to a buffer).
fn build(clips: &[ExportClip], opts: &ExportOptions) -> Result<Builder> {
    let Some(first) = clips.first() else {
        return Err(invalid("no clips to export"));
    };
    for c in clips {
        check_clip(c)?;
    }
    let mut b = Builder::new();
    let mut names = NameRegistry::default();
    let mut scene_nodes = Vec::new();
    match opts.arrangement {
        Arrangement::Animations => {
            let skeleton = &first.clip.skeleton;
            if let Some(other) = clips.iter().find(|c| c.clip.skeleton != *skeleton) {
                return Err(invalid(format!(
                    "clip '{}' has a different skeleton from '{}'; use the crowd arrangement",
                    other.name, first.name
                )));
            }
            let inst = add_instance(&mut b, &mut names, skeleton, opts, None, DVec3::ZERO)?;
            scene_nodes.extend(&inst.scene_nodes);
            let all: Vec<&Clip> = clips.iter().map(|c| c.clip).collect();
            let translated = translated_joints(skeleton, &all);
            for c in clips {
                let mut anim = new_animation(&c.name);
                add_clip_channels(
                    &mut b,
                    &mut anim,
                    c.clip,
                    &inst.joint_nodes,
                    &translated,
                    c.root_offset,
                );
                b.root.push(anim);
            }
        }
        Arrangement::Crowd => {
            let mut anim = new_animation("crowd");
            for c in clips {
                let skeleton = &c.clip.skeleton;
                let inst = add_instance(
                    &mut b,
                    &mut names,
                    skeleton,
                    opts,
                    Some(&c.name),
                    c.root_offset,
                )?;
                scene_nodes.extend(&inst.scene_nodes);
                let translated = translated_joints(skeleton, &[c.clip]);
                add_clip_channels(
                    &mut b,
                    &mut anim,
                    c.clip,
                    &inst.joint_nodes,
                    &translated,
                    DVec3::ZERO,
                );
            }
            b.root.push(anim);
        }
    }
    let scene = b.root.push(json::Scene {
        extensions: None,
        extras: Default::default(),
        name: Some("scene".into()),
        nodes: scene_nodes,
    });
    b.root.scene = Some(scene);
    pad_to_4(&mut b.bin, 0);
    Ok(b)
}

/// The clips as GLB bytes.
pub fn to_glb_bytes(clips: &[ExportClip], opts: &ExportOptions) -> Result<Vec<u8>> {
    let mut b = build(clips, opts)?;
    b.root.push(json::Buffer {
        byte_length: USize64::from(b.bin.len()),
        name: None,
        uri: None,
        extensions: None,
        extras: Default::default(),
    });
    let mut json_bytes = b.root.to_vec().map_err(|e| invalid(e.to_string()))?;
    pad_to_4(&mut json_bytes, b' ');
    let total = 12 + 8 + json_bytes.len() + 8 + b.bin.len();
    let total = u32::try_from(total).map_err(|_| invalid("the GLB would exceed 4 GiB"))?;
    let mut out = Vec::with_capacity(total as usize);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&total.to_le_bytes());
    out.extend_from_slice(&(json_bytes.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&json_bytes);
    out.extend_from_slice(&(b.bin.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&b.bin);
    Ok(out)
}

/// The clips as `.gltf` JSON text with the buffer embedded as a base64 data URI.
pub fn to_gltf_string(clips: &[ExportClip], opts: &ExportOptions) -> Result<String> {
    let mut b = build(clips, opts)?;
    let uri = format!("data:application/octet-stream;base64,{}", base64(&b.bin));
    b.root.push(json::Buffer {
        byte_length: USize64::from(b.bin.len()),
        name: None,
        uri: Some(uri),
        extensions: None,
        extras: Default::default(),
    });
    b.root
        .to_string_pretty()
        .map_err(|e| invalid(e.to_string()))
}

/// Writes a `.glb` atomically (`<path>.tmp`, then rename).
pub fn write_glb(path: &Path, clips: &[ExportClip], opts: &ExportOptions) -> Result<()> {
    crate::atomic::write_atomic(path, &to_glb_bytes(clips, opts)?)
}

/// Writes a `.gltf` with an embedded buffer atomically (`<path>.tmp`, then rename).
pub fn write_gltf(path: &Path, clips: &[ExportClip], opts: &ExportOptions) -> Result<()> {
    crate::atomic::write_atomic(path, to_gltf_string(clips, opts)?.as_bytes())
}

/// Standard base64 with padding (RFC 4648).
fn base64(bytes: &[u8]) -> String {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [
            chunk[0],
            *chunk.get(1).unwrap_or(&0),
            *chunk.get(2).unwrap_or(&0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for k in 0..4 {
            if k <= chunk.len() {
                out.push(char::from(ALPHABET[((n >> (18 - 6 * k)) & 63) as usize]));
            } else {
                out.push('=');
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::Pose;
    use crate::skeleton::{Channel, Joint};

    fn joint(name: &str, parent: Option<usize>, offset: [f64; 3]) -> Joint {
        Joint {
            name: name.into(),
            parent,
            offset: DVec3::from_array(offset),
            channels: vec![Channel::Zrotation, Channel::Xrotation, Channel::Yrotation],
            end_sites: vec![],
        }
    }

    /// Names that collide after sanitizing (`a.b` and `ab`), a namespace, an End Site.
    fn clip() -> Clip {
        let mut head = joint("Head", Some(1), [0.0, 0.4, 0.0]);
        head.end_sites.push(DVec3::new(0.0, 0.2, 0.0));
        let skeleton = Skeleton::new(vec![
            joint("rig:Hips", None, [0.0, 1.0, 0.0]),
            joint("Spine", Some(0), [0.0, 0.2, 0.0]),
            head,
            joint("a.b", Some(0), [0.2, -0.5, 0.0]),
            joint("ab", Some(0), [-0.2, -0.5, 0.0]),
        ])
        .unwrap();
        let poses = (0..5)
            .map(|f| {
                let mut p = fk::rest_pose(&skeleton);
                p.rotations[1] = DQuat::from_rotation_z(0.2 * f as f64);
                // A sign flip on frame 3 must be undone by hemisphere continuity.
                if f == 3 {
                    p.rotations[1] = -p.rotations[1];
                }
                p.translations[0] = DVec3::new(0.1 * f as f64, 1.0, 0.0);
                p
            })
            .collect::<Vec<Pose>>();
        Clip {
            skeleton,
            poses,
            frame_time: 1.0 / 30.0,
        }
    }

    fn export<'a>(clip: &'a Clip, name: &str) -> ExportClip<'a> {
        ExportClip {
            clip,
            name: name.into(),
            root_offset: DVec3::ZERO,
        }
    }

    #[test]
    fn sanitizing_matches_three_js() {
        assert_eq!(sanitize_node_name("mixamorig:Hips"), "mixamorigHips");
        assert_eq!(sanitize_node_name("toe1-1.R"), "toe1-1R");
        assert_eq!(sanitize_node_name("left arm [2]/x"), "left_arm_2x");
        let mut names = NameRegistry::default();
        assert_eq!(names.claim("a.b"), "a.b");
        assert_eq!(names.claim("ab"), "ab_1");
        assert_eq!(names.claim("ab_1"), "ab_1_1");
    }

    #[test]
    fn base64_matches_rfc4648_vectors() {
        let cases = [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foobar", "Zm9vYmFy"),
        ];
        for (plain, encoded) in cases {
            assert_eq!(base64(plain.as_bytes()), encoded);
        }
    }

    #[test]
    fn glb_layout_is_padded_and_parses() {
        let c = clip();
        let bytes = to_glb_bytes(&[export(&c, "sample_00")], &ExportOptions::default()).unwrap();
        assert_eq!(&bytes[..4], b"glTF");
        assert_eq!(u32::from_le_bytes(bytes[4..8].try_into().unwrap()), 2);
        assert_eq!(
            u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize,
            bytes.len()
        );
        let json_len = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
        assert_eq!(json_len % 4, 0);
        assert_eq!(&bytes[16..20], b"JSON");
        assert_eq!(bytes.len() % 4, 0);
        let (doc, buffers, _) = ::gltf::import_slice(&bytes).unwrap();
        // Names: verbatim, except the sanitizing collision, which keeps the original in extras.
        let names: Vec<&str> = doc.nodes().filter_map(|n| n.name()).collect();
        assert_eq!(
            names[..6],
            ["rig:Hips", "Spine", "Head", "a.b", "ab_1", "Head_end"]
        );
        let raw = doc.as_json().nodes[4].extras.as_ref().unwrap().get();
        assert_eq!(raw, r#"{"joint":"ab"}"#);
        for view in doc.views() {
            assert_eq!(view.offset() % 4, 0);
        }
        let skin = doc.skins().next().unwrap();
        assert_eq!(skin.joints().count(), 6);
        assert_eq!(skin.skeleton().unwrap().index(), 0);
        let ibm: Vec<[[f32; 4]; 4]> = skin
            .reader(|b| Some(&buffers[b.index()]))
            .read_inverse_bind_matrices()
            .unwrap()
            .collect();
        // Head rest world position is (0, 1.6, 0); End Site (0, 1.8, 0).
        assert_eq!(ibm[2][3], [0.0, -1.6, 0.0, 1.0]);
        assert!((ibm[5][3][1] + 1.8).abs() < 1e-6);
        let anim = doc.animations().next().unwrap();
        assert_eq!(anim.name(), Some("sample_00"));
        // 5 rotation channels + the root translation.
        assert_eq!(anim.channels().count(), 6);
        let spine = anim
            .channels()
            .find(|ch| {
                ch.target().node().index() == 1
                    && ch.target().property() == ::gltf::animation::Property::Rotation
            })
            .unwrap();
        let reader = spine.reader(|b| Some(&buffers[b.index()]));
        let times: Vec<f32> = reader.read_inputs().unwrap().collect();
        assert_eq!(times.len(), 5);
        assert!((times[4] - 4.0 / 30.0).abs() < 1e-7);
        let Some(::gltf::animation::util::ReadOutputs::Rotations(r)) = reader.read_outputs() else {
            panic!("rotation outputs");
        };
        let q: Vec<[f32; 4]> = r.into_f32().collect();
        for k in 1..5 {
            let dot: f32 = (0..4).map(|i| q[k][i] * q[k - 1][i]).sum();
            assert!(dot > 0.0, "frame {k} flips hemisphere");
        }
        let want = DQuat::from_rotation_z(0.6).as_quat();
        assert!((q[3][2] - want.z).abs() < 1e-6 && (q[3][3] - want.w).abs() < 1e-6);
    }

    #[test]
    fn gltf_text_embeds_the_buffer() {
        let c = clip();
        let text = to_gltf_string(
            &[export(&c, "a"), export(&c, "b")],
            &ExportOptions::default(),
        )
        .unwrap();
        assert!(text.contains("data:application/octet-stream;base64,"));
        let (doc, _, _) = ::gltf::import_slice(text.as_bytes()).unwrap();
        let anims: Vec<_> = doc
            .animations()
            .filter_map(|a| a.name().map(String::from))
            .collect();
        assert_eq!(anims, ["a", "b"]);
    }

    #[test]
    fn no_mesh_means_no_skin() {
        let c = clip();
        let opts = ExportOptions {
            mesh: false,
            end_sites: false,
            ..ExportOptions::default()
        };
        let bytes = to_glb_bytes(&[export(&c, "s")], &opts).unwrap();
        let (doc, _, _) = ::gltf::import_slice(&bytes).unwrap();
        assert_eq!(doc.skins().count(), 0);
        assert_eq!(doc.meshes().count(), 0);
        assert_eq!(doc.nodes().count(), 5);
    }

    #[test]
    fn crowd_has_one_instance_per_clip() {
        let c = clip();
        let clips = [
            ExportClip {
                root_offset: DVec3::new(2.0, 0.0, 0.0),
                ..export(&c, "sample_00")
            },
            export(&c, "sample_01"),
        ];
        let opts = ExportOptions {
            arrangement: Arrangement::Crowd,
            ..ExportOptions::default()
        };
        let bytes = to_glb_bytes(&clips, &opts).unwrap();
        let (doc, _, _) = ::gltf::import_slice(&bytes).unwrap();
        assert_eq!(doc.skins().count(), 2);
        assert_eq!(doc.animations().count(), 1);
        let parent = doc.nodes().find(|n| n.name() == Some("sample_00")).unwrap();
        assert_eq!(parent.transform().decomposed().0, [2.0, 0.0, 0.0]);
        assert!(doc.nodes().any(|n| n.name() == Some("sample_01_rig:Hips")));
        let sanitized: HashSet<String> = doc
            .nodes()
            .filter_map(|n| n.name().map(sanitize_node_name))
            .collect();
        assert_eq!(sanitized.len(), doc.nodes().count());
    }

    #[test]
    fn rejects_mismatched_skeletons_and_empty_input() {
        let a = clip();
        let mut b = clip();
        b.skeleton = Skeleton::new(a.skeleton.joints()[..4].to_vec()).unwrap();
        for p in &mut b.poses {
            p.rotations.truncate(4);
            p.translations.truncate(4);
        }
        let err = to_glb_bytes(
            &[export(&a, "a"), export(&b, "b")],
            &ExportOptions::default(),
        );
        assert!(err.unwrap_err().to_string().contains("different skeleton"));
        assert!(to_glb_bytes(&[], &ExportOptions::default()).is_err());
    }

    #[test]
    fn values_past_f32_range_are_refused_naming_the_joint() {
        let mut a = clip();
        a.poses[1].translations[0] = DVec3::new(1e200, 0.0, 0.0);
        let err = to_glb_bytes(&[export(&a, "a")], &ExportOptions::default())
            .unwrap_err()
            .to_string();
        let root = &a.skeleton.joints()[0].name;
        assert!(err.contains(&format!("frame 1 joint '{root}'")), "{err}");
        let mut b = clip();
        let mut joints = b.skeleton.joints().to_vec();
        joints[1].offset = DVec3::new(0.0, 1e300, 0.0);
        b.skeleton = Skeleton::new(joints).unwrap();
        let err = to_glb_bytes(&[export(&b, "b")], &ExportOptions::default())
            .unwrap_err()
            .to_string();
        assert!(err.contains("32-bit float"), "{err}");
        // An End Site too (it becomes a node and part of the mesh).
        let mut c = clip();
        let mut joints = c.skeleton.joints().to_vec();
        let leaf = joints.len() - 1;
        joints[leaf].end_sites = vec![DVec3::new(0.0, 1e300, 0.0)];
        c.skeleton = Skeleton::new(joints).unwrap();
        let err = to_glb_bytes(&[export(&c, "c")], &ExportOptions::default())
            .unwrap_err()
            .to_string();
        assert!(err.contains("End Site"), "{err}");
    }
}
