//! Server-rendered frames: one thread owns the GPU (found on the first request; with none,
//! every render answers `Unavailable` naming why) and a renderer with each asset uploaded
//! once by content hash. Requests queue in a small bounded channel: a full queue is
//! `Unavailable`, never an unbounded backlog.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use rigstream_anim::glam::Vec3;
use rigstream_proto::v1 as pb;
use rigstream_render::{
    AssetHandle, Backend, Camera, Encoding, Frame, Gpu, Instance, Renderer, Shading, Skinning,
    instance_from_pose,
};
use tokio::sync::oneshot;

use crate::convert;
use crate::error::{Result, ServiceError};
use crate::library::Imported;

/// The largest side of a server-rendered image.
pub const MAX_RENDER_SIDE: u32 = 2048;
/// Requests waiting for the GPU before more are refused.
pub const RENDER_QUEUE: usize = 8;
/// Distinct assets kept uploaded before the renderer starts afresh.
const MAX_UPLOADED: usize = 256;

/// A validated render request, less the scene state.
#[derive(Debug, Clone)]
pub struct RenderJob {
    width: u32,
    height: u32,
    camera: Option<Camera>,
    shading: Shading,
    skinning: Skinning,
    format: pb::ImageFormat,
    quality: u8,
    outline: bool,
    msaa: bool,
    characters: Vec<u64>,
    /// Frames a stream skipped before this one.
    pub skipped: u64,
}

impl RenderJob {
    /// Checks a request's sizes, camera and enums.
    ///
    /// # Errors
    /// [`ServiceError::InvalidArgument`] naming the field.
    pub fn from_request(r: &pb::RenderRequest) -> Result<Self> {
        let side = |v: u32, what: &str| -> Result<u32> {
            match v {
                0 => Ok(512),
                1..=MAX_RENDER_SIDE => Ok(v),
                _ => Err(ServiceError::InvalidArgument(format!(
                    "{what} {v}: at most {MAX_RENDER_SIDE}"
                ))),
            }
        };
        let camera = r.camera.as_ref().map(request_camera).transpose()?;
        let (shading, skinning) = request_styles(r)?;
        let format = match pb::ImageFormat::try_from(r.format) {
            Ok(pb::ImageFormat::Unspecified) => pb::ImageFormat::Png,
            Ok(f) => f,
            Err(_) => {
                return Err(ServiceError::InvalidArgument(format!(
                    "format {} is not an ImageFormat",
                    r.format
                )));
            }
        };
        if r.quality > 100 {
            return Err(ServiceError::InvalidArgument(format!(
                "quality {}: 1..=100",
                r.quality
            )));
        }
        if r.character_ids.len() > rigstream_render::MAX_INSTANCES {
            return Err(ServiceError::InvalidArgument(format!(
                "{} character ids: at most {}",
                r.character_ids.len(),
                rigstream_render::MAX_INSTANCES
            )));
        }
        Ok(Self {
            width: side(r.width, "width")?,
            height: side(r.height, "height")?,
            camera,
            shading,
            skinning,
            format,
            quality: if r.quality == 0 { 85 } else { r.quality as u8 },
            outline: !r.no_outline,
            msaa: !r.no_msaa,
            characters: r.character_ids.clone(),
            skipped: 0,
        })
    }
}

/// A request's camera, checked (fov 0: 45°).
fn request_camera(c: &pb::Camera) -> Result<Camera> {
    let v = |v: &Option<pb::Vec3>, what: &str| {
        v.as_ref()
            .map(|v| Vec3::new(v.x, v.y, v.z))
            .ok_or_else(|| ServiceError::InvalidArgument(format!("camera.{what} is missing")))
    };
    let cam = Camera {
        position: v(&c.position, "position")?,
        target: v(&c.target, "target")?,
        fov_y_deg: if c.fov_y_deg == 0.0 {
            45.0
        } else {
            c.fov_y_deg
        },
    };
    cam.validate()
        .map_err(|e| ServiceError::InvalidArgument(e.to_string()))?;
    Ok(cam)
}

/// A request's shading and skinning enums (unspecified: lit, linear).
fn request_styles(r: &pb::RenderRequest) -> Result<(Shading, Skinning)> {
    let shading = match pb::Shading::try_from(r.shading) {
        Ok(pb::Shading::Unspecified | pb::Shading::Lit) => Shading::Lit,
        Ok(pb::Shading::Toon) => Shading::Toon,
        Ok(pb::Shading::Flat) => Shading::Flat,
        Err(_) => {
            return Err(ServiceError::InvalidArgument(format!(
                "shading {} is not a Shading",
                r.shading
            )));
        }
    };
    let skinning = match pb::Skinning::try_from(r.skinning) {
        Ok(pb::Skinning::Unspecified | pb::Skinning::Linear) => Skinning::Linear,
        Ok(pb::Skinning::DualQuaternion) => Skinning::DualQuaternion,
        Err(_) => {
            return Err(ServiceError::InvalidArgument(format!(
                "skinning {} is not a Skinning",
                r.skinning
            )));
        }
    };
    Ok((shading, skinning))
}

struct Job {
    job: RenderJob,
    state: pb::SceneState,
    assets: HashMap<String, Arc<Imported>>,
    reply: oneshot::Sender<Result<pb::RenderResponse>>,
}

/// The render thread's handle.
#[derive(Debug)]
pub struct RenderWorker {
    tx: Mutex<std::sync::mpsc::SyncSender<Job>>,
}

impl std::fmt::Debug for Job {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("render job")
    }
}

impl RenderWorker {
    /// Starts the thread (the GPU is looked for on the first request, so a server without
    /// one starts as fast as any).
    pub fn start() -> Self {
        let (tx, rx) = std::sync::mpsc::sync_channel::<Job>(RENDER_QUEUE);
        std::thread::Builder::new()
            .name("rigstream-render".into())
            .spawn(move || worker(rx))
            .expect("spawning the render thread");
        Self { tx: Mutex::new(tx) }
    }

    /// Renders `state` as `job` asks.
    ///
    /// # Errors
    /// [`ServiceError::Unavailable`] with no GPU or a full queue, [`ServiceError::InvalidArgument`]
    /// for what the renderer refuses.
    pub async fn render(
        &self,
        job: RenderJob,
        state: pb::SceneState,
        assets: HashMap<String, Arc<Imported>>,
    ) -> Result<pb::RenderResponse> {
        let (reply, rx) = oneshot::channel();
        let sent = self
            .tx
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .try_send(Job {
                job,
                state,
                assets,
                reply,
            });
        match sent {
            Ok(()) => {}
            Err(std::sync::mpsc::TrySendError::Full(_)) => {
                return Err(ServiceError::Unavailable(format!(
                    "{RENDER_QUEUE} renders are already waiting for the GPU; retry"
                )));
            }
            Err(std::sync::mpsc::TrySendError::Disconnected(_)) => {
                return Err(ServiceError::Unavailable(
                    "the render thread has stopped".into(),
                ));
            }
        }
        rx.await
            .map_err(|_| ServiceError::Unavailable("the render thread has stopped".into()))?
    }
}

struct Gpus {
    renderer: Renderer,
    /// Uploads by the asset they were made from (its address, the asset held with the
    /// handle so the address stays its own): one file drawn at two scales is two assets.
    uploaded: HashMap<usize, (Arc<rigstream_assets::Asset>, AssetHandle)>,
}

fn worker(rx: std::sync::mpsc::Receiver<Job>) {
    let mut gpu: Option<std::result::Result<Gpus, String>> = None;
    while let Ok(j) = rx.recv() {
        let g = gpu.get_or_insert_with(|| {
            let made = Backend::from_env().and_then(Gpu::new).and_then(|g| {
                let desc = g.describe();
                tracing::info!("rendering on {desc}");
                Renderer::new(Arc::new(g))
            });
            match made {
                Ok(renderer) => Ok(Gpus {
                    renderer,
                    uploaded: HashMap::new(),
                }),
                Err(e) => {
                    tracing::warn!("no GPU for server-rendered frames: {e}");
                    Err(e.to_string())
                }
            }
        });
        let out = match g {
            Err(reason) => Err(ServiceError::Unavailable(format!(
                "server rendering has no GPU: {reason}"
            ))),
            Ok(g) => draw(g, &j),
        };
        let _ = j.reply.send(out);
    }
}

/// A renderer error as the service reports it: a bad request names the field, anything
/// else is internal.
fn render_error(e: rigstream_render::RenderError) -> ServiceError {
    match e {
        rigstream_render::RenderError::BadRequest(m) => ServiceError::InvalidArgument(m),
        other => ServiceError::Internal(format!("render: {other}")),
    }
}

/// The job's characters as instances, their assets uploaded on first use (the renderer
/// starts over when the uploads would pass `MAX_UPLOADED`).
fn instances(g: &mut Gpus, j: &Job) -> Result<Vec<Instance>> {
    let bad = render_error;
    if g.uploaded.len() + j.assets.len() > MAX_UPLOADED {
        let gpu = g.renderer.gpu().clone();
        g.renderer = Renderer::new(gpu).map_err(bad)?;
        g.uploaded.clear();
    }
    let mut instances: Vec<Instance> = Vec::new();
    for c in &j.state.characters {
        if !j.job.characters.is_empty() && !j.job.characters.contains(&c.character_id) {
            continue;
        }
        let Some(imported) = j.assets.get(&c.asset_hash) else {
            continue;
        };
        let key = Arc::as_ptr(&imported.asset) as usize;
        let handle = match g.uploaded.get(&key) {
            Some((_, h)) => *h,
            None => {
                let h = g.renderer.upload(&imported.asset).map_err(bad)?;
                g.uploaded.insert(key, (imported.asset.clone(), h));
                h
            }
        };
        let local = c
            .local
            .iter()
            .map(convert::from_transform)
            .collect::<Result<Vec<_>>>()?;
        let world = convert::from_transform(c.world.as_ref().unwrap_or(&pb::Transform::default()))?;
        instances.push(
            instance_from_pose(
                handle,
                &imported.asset.skeleton,
                &local,
                world.to_affine(),
                &c.morph_weights,
            )
            .map_err(bad)?,
        );
    }
    Ok(instances)
}

fn draw(g: &mut Gpus, j: &Job) -> Result<pb::RenderResponse> {
    let bad = render_error;
    let instances = instances(g, j)?;
    for id in &j.job.characters {
        if !j.state.characters.iter().any(|c| c.character_id == *id) {
            return Err(ServiceError::NotFound(format!(
                "no character {id} in this scene"
            )));
        }
    }
    let camera = j
        .job
        .camera
        .unwrap_or_else(|| match g.renderer.bounds(&instances) {
            Some((c, r)) => Camera::framing(c, r),
            None => Camera {
                position: Vec3::new(0.0, 1.5, 5.0),
                target: Vec3::new(0.0, 1.0, 0.0),
                fov_y_deg: 45.0,
            },
        });
    let mut frame = Frame::new(j.job.width, j.job.height, camera, &instances);
    frame.shading = j.job.shading;
    frame.skinning = j.job.skinning;
    frame.outline = j.job.outline;
    frame.msaa = j.job.msaa;
    if frame.shading == Shading::Flat {
        frame.background = [0.0, 0.0, 0.0, 1.0];
    }
    let img = g.renderer.render(&frame).map_err(bad)?;
    let enc = match j.job.format {
        pb::ImageFormat::Jpeg => Encoding::Jpeg(j.job.quality),
        pb::ImageFormat::Rgba8 => Encoding::Rgba8,
        _ => Encoding::Png,
    };
    Ok(pb::RenderResponse {
        tick: j.state.tick,
        width: img.width,
        height: img.height,
        format: j.job.format as i32,
        image: img.encode(enc).map_err(bad)?,
        adapter: g.renderer.gpu().describe(),
        skipped: j.job.skipped,
    })
}

/// The query of `GET /v1/scenes/{id}/frame.png` and of the frame stream.
#[derive(Debug, Default, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameQuery {
    /// 0: now.
    #[serde(default)]
    pub tick: u64,
    /// Pixels (0: 512).
    #[serde(default)]
    pub width: u32,
    /// Pixels (0: 512).
    #[serde(default)]
    pub height: u32,
    /// `lit`, `toon` or `flat`.
    pub shading: Option<String>,
    /// `lbs` or `dqs`.
    pub skinning: Option<String>,
    /// Comma-separated character ids.
    pub characters: Option<String>,
    /// `X,Y,Z:TX,TY,TZ[:FOV]`.
    pub camera: Option<String>,
    /// JPEG quality.
    #[serde(default)]
    pub quality: u32,
    /// `false` turns toon outlines off.
    pub outline: Option<bool>,
    /// `false` turns 4× multisampling off.
    pub msaa: Option<bool>,
    /// `png` or `jpeg` (streams; default jpeg).
    pub format: Option<String>,
    /// Frames per second of a stream (1..=30, default 10).
    pub fps: Option<f32>,
    /// A browser ticket (streams).
    pub ticket: Option<String>,
}

/// Parses `X,Y,Z:TX,TY,TZ[:FOV]`.
///
/// # Errors
/// [`ServiceError::InvalidArgument`].
pub fn parse_camera(s: &str) -> Result<pb::Camera> {
    let bad =
        || ServiceError::InvalidArgument(format!("camera `{s}`: expected X,Y,Z:TX,TY,TZ[:FOV]"));
    let parts: Vec<&str> = s.split(':').collect();
    if !(2..=3).contains(&parts.len()) {
        return Err(bad());
    }
    let v = |t: &str| -> Result<pb::Vec3> {
        let n: Vec<f32> = t
            .split(',')
            .map(|x| x.trim().parse::<f32>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| bad())?;
        match n[..] {
            [x, y, z] => Ok(pb::Vec3 { x, y, z }),
            _ => Err(bad()),
        }
    };
    Ok(pb::Camera {
        position: Some(v(parts[0])?),
        target: Some(v(parts[1])?),
        fov_y_deg: match parts.get(2) {
            Some(f) => f.parse().map_err(|_| bad())?,
            None => 0.0,
        },
    })
}

impl FrameQuery {
    /// The request it describes (`format` given by the URL's extension for single frames).
    ///
    /// # Errors
    /// [`ServiceError::InvalidArgument`] naming the parameter.
    pub fn to_request(&self, scene_id: &str, format: pb::ImageFormat) -> Result<pb::RenderRequest> {
        let shading = match self.shading.as_deref() {
            None | Some("lit") => pb::Shading::Lit,
            Some("toon") => pb::Shading::Toon,
            Some("flat") => pb::Shading::Flat,
            Some(o) => {
                return Err(ServiceError::InvalidArgument(format!(
                    "shading `{o}`: use lit, toon or flat"
                )));
            }
        };
        let skinning = match self.skinning.as_deref() {
            None | Some("lbs") => pb::Skinning::Linear,
            Some("dqs") => pb::Skinning::DualQuaternion,
            Some(o) => {
                return Err(ServiceError::InvalidArgument(format!(
                    "skinning `{o}`: use lbs or dqs"
                )));
            }
        };
        let character_ids = match self.characters.as_deref() {
            None | Some("") => Vec::new(),
            Some(list) => list
                .split(',')
                .map(|c| {
                    c.trim().parse::<u64>().map_err(|_| {
                        ServiceError::InvalidArgument(format!("characters: `{c}` is not an id"))
                    })
                })
                .collect::<Result<_>>()?,
        };
        Ok(pb::RenderRequest {
            scene_id: scene_id.to_owned(),
            tick: self.tick,
            camera: self.camera.as_deref().map(parse_camera).transpose()?,
            width: self.width,
            height: self.height,
            format: format as i32,
            shading: shading as i32,
            skinning: skinning as i32,
            character_ids,
            quality: self.quality,
            no_outline: self.outline == Some(false),
            no_msaa: self.msaa == Some(false),
        })
    }
}
