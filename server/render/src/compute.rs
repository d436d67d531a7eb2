//! Skinning and morphing as compute passes (skin_lbs / skin_dqs / morph .comp.wgsl), with
//! the results read back: what the GPU-vs-CPU test checks and the throughput bench times.

use std::sync::Arc;

use rigstream_anim::glam::{Affine3A, Mat4, Vec3};
use rigstream_anim::{DualQuat, MeshPrimitive};
use wgpu::util::DeviceExt;

use crate::{Gpu, RenderError, Skinning, shaders};

const WORKGROUP: u32 = 64;

/// Skinned (or morphed) positions and normals read back from the GPU.
#[derive(Debug, Clone, PartialEq)]
pub struct SkinOutput {
    /// Positions.
    pub positions: Vec<Vec3>,
    /// Unit normals (zero where the input had none).
    pub normals: Vec<Vec3>,
}

/// The compute pipelines.
#[derive(Debug)]
pub struct ComputeSkinner {
    gpu: Arc<Gpu>,
    lbs: wgpu::ComputePipeline,
    dqs: wgpu::ComputePipeline,
    morph: wgpu::ComputePipeline,
}

/// A mesh's input buffers on the GPU, ready to be skinned many times.
#[derive(Debug)]
pub struct SkinJob {
    vertex_count: u32,
    influences: u32,
    positions: wgpu::Buffer,
    normals: wgpu::Buffer,
    joints: wgpu::Buffer,
    weights: wgpu::Buffer,
    out_positions: wgpu::Buffer,
    out_normals: wgpu::Buffer,
}

fn pipeline(
    device: &wgpu::Device,
    file: &str,
    entry: &str,
) -> Result<wgpu::ComputePipeline, RenderError> {
    shaders::validate(file)?;
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(file),
        source: wgpu::ShaderSource::Wgsl(shaders::source(file)?.into()),
    });
    Ok(
        device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(file),
            layout: None,
            module: &module,
            entry_point: Some(entry),
            compilation_options: Default::default(),
            cache: None,
        }),
    )
}

fn vec4s(v: &[Vec3], w: f32) -> Vec<u8> {
    v.iter()
        .flat_map(|p| [p.x, p.y, p.z, w])
        .flat_map(f32::to_le_bytes)
        .collect()
}

fn init(
    device: &wgpu::Device,
    label: &str,
    bytes: &[u8],
    usage: wgpu::BufferUsages,
) -> wgpu::Buffer {
    let zeros = [0u8; 64];
    device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some(label),
        contents: if bytes.is_empty() { &zeros } else { bytes },
        usage,
    })
}

fn out_buffer(device: &wgpu::Device, label: &str, n: u32) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: (n.max(4) as u64) * 16,
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    })
}

impl ComputeSkinner {
    /// Builds the three compute pipelines.
    ///
    /// # Errors
    /// A shader's [`RenderError`], or [`RenderError::Gpu`].
    pub fn new(gpu: Arc<Gpu>) -> Result<Self, RenderError> {
        let g = gpu.clone();
        g.scoped(|| {
            let d = &gpu.device;
            Ok(Self {
                lbs: pipeline(d, "skin_lbs.comp.wgsl", "skin")?,
                dqs: pipeline(d, "skin_dqs.comp.wgsl", "skin")?,
                morph: pipeline(d, "morph.comp.wgsl", "morph")?,
                gpu: gpu.clone(),
            })
        })
    }

    /// Uploads a skinned primitive's (already morphed, if `positions` is given) inputs.
    ///
    /// # Errors
    /// [`RenderError::BadRequest`] for a primitive without influences or mismatched
    /// positions, [`RenderError::Gpu`].
    pub fn prepare(
        &self,
        mesh: &MeshPrimitive,
        positions: Option<(&[Vec3], &[Vec3])>,
    ) -> Result<SkinJob, RenderError> {
        let inf = mesh
            .influences
            .as_ref()
            .ok_or_else(|| RenderError::BadRequest("the primitive is not skinned".into()))?;
        let n = mesh.vertex_count();
        let normals_in = mesh.normals.clone().unwrap_or_else(|| vec![Vec3::ZERO; n]);
        let (pos, nrm) = positions.unwrap_or((&mesh.positions, &normals_in));
        if pos.len() != n || nrm.len() != n {
            return Err(RenderError::BadRequest(format!(
                "{} positions and {} normals for a {n}-vertex primitive",
                pos.len(),
                nrm.len()
            )));
        }
        let k = inf.per_vertex();
        let groups = k.div_ceil(4);
        let mut joints = vec![0u32; n * groups * 4];
        let mut weights = vec![0f32; n * groups * 4];
        for v in 0..n {
            for s in 0..k {
                joints[v * groups * 4 + s] = inf.joints()[v * k + s] as u32;
                weights[v * groups * 4 + s] = inf.weights()[v * k + s];
            }
        }
        let d = &self.gpu.device;
        let st = wgpu::BufferUsages::STORAGE;
        self.gpu.scoped(|| {
            Ok(SkinJob {
                vertex_count: n as u32,
                influences: (groups * 4) as u32,
                positions: init(d, "positions", &vec4s(pos, 1.0), st),
                normals: init(d, "normals", &vec4s(nrm, 0.0), st),
                joints: init(
                    d,
                    "joints",
                    &joints
                        .iter()
                        .flat_map(|j| j.to_le_bytes())
                        .collect::<Vec<_>>(),
                    st,
                ),
                weights: init(
                    d,
                    "weights",
                    &weights
                        .iter()
                        .flat_map(|w| w.to_le_bytes())
                        .collect::<Vec<_>>(),
                    st,
                ),
                out_positions: out_buffer(d, "skinned positions", n as u32),
                out_normals: out_buffer(d, "skinned normals", n as u32),
            })
        })
    }

    /// Skins a prepared job with a 3×4 palette (LBS) or dual quaternions (DQS) and waits
    /// for the GPU (no readback).
    ///
    /// # Errors
    /// [`RenderError::BadRequest`] for an empty palette, [`RenderError::Gpu`].
    pub fn dispatch(
        &self,
        job: &SkinJob,
        method: Skinning,
        palette: &[Affine3A],
        dual_quats: &[DualQuat],
    ) -> Result<(), RenderError> {
        let d = &self.gpu.device;
        let bytes: Vec<u8> = match method {
            Skinning::Linear => palette
                .iter()
                .flat_map(|m| Mat4::from(*m).to_cols_array())
                .flat_map(f32::to_le_bytes)
                .collect(),
            Skinning::DualQuaternion => dual_quats
                .iter()
                .flat_map(|q| q.real.to_array().into_iter().chain(q.dual.to_array()))
                .flat_map(f32::to_le_bytes)
                .collect(),
        };
        if bytes.is_empty() {
            return Err(RenderError::BadRequest("an empty palette".into()));
        }
        self.gpu.scoped(|| {
            let params: Vec<u8> = [job.vertex_count, job.influences, 0, 0]
                .iter()
                .flat_map(|v| v.to_le_bytes())
                .collect();
            let params = init(d, "params", &params, wgpu::BufferUsages::UNIFORM);
            let palette = init(d, "palette", &bytes, wgpu::BufferUsages::STORAGE);
            let pipeline = match method {
                Skinning::Linear => &self.lbs,
                Skinning::DualQuaternion => &self.dqs,
            };
            let buffers = [
                &params,
                &palette,
                &job.positions,
                &job.normals,
                &job.joints,
                &job.weights,
                &job.out_positions,
                &job.out_normals,
            ];
            self.run(pipeline, &buffers, job.vertex_count)
        })
    }

    fn run(
        &self,
        pipeline: &wgpu::ComputePipeline,
        buffers: &[&wgpu::Buffer],
        n: u32,
    ) -> Result<(), RenderError> {
        let d = &self.gpu.device;
        let entries: Vec<wgpu::BindGroupEntry<'_>> = buffers
            .iter()
            .enumerate()
            .map(|(i, b)| wgpu::BindGroupEntry {
                binding: i as u32,
                resource: b.as_entire_binding(),
            })
            .collect();
        let group = d.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("compute"),
            layout: &pipeline.get_bind_group_layout(0),
            entries: &entries,
        });
        let mut encoder = d.create_command_encoder(&Default::default());
        {
            let mut pass = encoder.begin_compute_pass(&Default::default());
            pass.set_pipeline(pipeline);
            pass.set_bind_group(0, &group, &[]);
            pass.dispatch_workgroups(n.div_ceil(WORKGROUP), 1, 1);
        }
        self.gpu.queue.submit([encoder.finish()]);
        self.gpu.wait()
    }

    /// Reads a job's skinned positions and normals back.
    ///
    /// # Errors
    /// [`RenderError::Gpu`].
    pub fn read(&self, job: &SkinJob) -> Result<SkinOutput, RenderError> {
        self.read_pair(&job.out_positions, &job.out_normals, job.vertex_count)
    }

    fn read_pair(
        &self,
        p: &wgpu::Buffer,
        nrm: &wgpu::Buffer,
        n: u32,
    ) -> Result<SkinOutput, RenderError> {
        let d = &self.gpu.device;
        let size = n as u64 * 16;
        let staging = |label| {
            d.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: size.max(16),
                usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
                mapped_at_creation: false,
            })
        };
        let (sp, sn) = (staging("read positions"), staging("read normals"));
        let mut encoder = d.create_command_encoder(&Default::default());
        if size > 0 {
            encoder.copy_buffer_to_buffer(p, 0, &sp, 0, size);
            encoder.copy_buffer_to_buffer(nrm, 0, &sn, 0, size);
        }
        self.gpu.queue.submit([encoder.finish()]);
        let unpack = |bytes: Vec<u8>| -> Vec<Vec3> {
            bytes
                .chunks_exact(16)
                .take(n as usize)
                .map(|c| {
                    let f = |i: usize| f32::from_le_bytes([c[i], c[i + 1], c[i + 2], c[i + 3]]);
                    Vec3::new(f(0), f(4), f(8))
                })
                .collect()
        };
        Ok(SkinOutput {
            positions: unpack(self.gpu.read_buffer(&sp)?),
            normals: unpack(self.gpu.read_buffer(&sn)?),
        })
    }

    /// Morphs a primitive on the GPU with `weights` (one per target; only non-zero ones are
    /// sent) and reads the result back.
    ///
    /// # Errors
    /// [`RenderError::BadRequest`] for a weight count other than the target count,
    /// [`RenderError::Gpu`].
    pub fn morph(&self, mesh: &MeshPrimitive, weights: &[f32]) -> Result<SkinOutput, RenderError> {
        if weights.len() != mesh.morph_targets.len() {
            return Err(RenderError::BadRequest(format!(
                "{} morph weights for {} targets",
                weights.len(),
                mesh.morph_targets.len()
            )));
        }
        let n = mesh.vertex_count();
        let d = &self.gpu.device;
        let st = wgpu::BufferUsages::STORAGE;
        let normals = mesh.normals.clone().unwrap_or_else(|| vec![Vec3::ZERO; n]);
        let mut pd = Vec::new();
        let mut nd = Vec::new();
        for t in &mesh.morph_targets {
            pd.extend(vec4s(
                t.positions.as_deref().unwrap_or(&vec![Vec3::ZERO; n]),
                0.0,
            ));
            nd.extend(vec4s(
                t.normals.as_deref().unwrap_or(&vec![Vec3::ZERO; n]),
                0.0,
            ));
        }
        let active: Vec<u8> = weights
            .iter()
            .enumerate()
            .filter(|(_, w)| **w != 0.0 && w.is_finite())
            .flat_map(|(t, w)| (t as u32).to_le_bytes().into_iter().chain(w.to_le_bytes()))
            .collect();
        let count = (active.len() / 8) as u32;
        self.gpu.scoped(|| {
            let params: Vec<u8> = [n as u32, count, 0, 0]
                .iter()
                .flat_map(|v| v.to_le_bytes())
                .collect();
            let bufs = [
                init(d, "params", &params, wgpu::BufferUsages::UNIFORM),
                init(d, "active morphs", &active, st),
                init(d, "position deltas", &pd, st),
                init(d, "normal deltas", &nd, st),
                init(d, "positions", &vec4s(&mesh.positions, 1.0), st),
                init(d, "normals", &vec4s(&normals, 0.0), st),
                out_buffer(d, "morphed positions", n as u32),
                out_buffer(d, "morphed normals", n as u32),
            ];
            let refs: Vec<&wgpu::Buffer> = bufs.iter().collect();
            self.run(&self.morph, &refs, n as u32)?;
            self.read_pair(&bufs[6], &bufs[7], n as u32)
        })
    }
}
