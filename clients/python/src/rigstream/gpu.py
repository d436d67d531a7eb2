"""GPU linear-blend skinning with wgpu (wgpu-py): a compute shader over the mesh's vertices
with the palette of one frame. Runs on any adapter wgpu finds (lavapipe on a CPU machine).
wgpu comes with the package's ``gpu`` extra: ``pip install 'rigstream[gpu]'``."""

from __future__ import annotations

from types import ModuleType

import numpy as np

#: How to get wgpu, for the error when it is missing.
INSTALL_HINT = (
    "GPU skinning needs wgpu, the package's `gpu` extra: pip install 'rigstream[gpu]' "
    "(from a checkout: pip install './clients/python[gpu]')"
)


def require_wgpu() -> ModuleType:
    """The ``wgpu`` module; ``ImportError`` saying how to install it when it is missing."""
    try:
        import wgpu
    except ImportError as e:
        raise ImportError(f"{INSTALL_HINT} ({e})", name="wgpu") from None
    return wgpu


SHADER = """
@group(0) @binding(0) var<storage, read> positions: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> joints: array<vec4<u32>>;
@group(0) @binding(2) var<storage, read> weights: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> palette: array<mat4x4<f32>>;
@group(0) @binding(4) var<storage, read_write> skinned: array<vec4<f32>>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) id: vec3<u32>) {
    let i = id.x;
    if (i >= arrayLength(&positions)) {
        return;
    }
    let j = joints[i];
    let w = weights[i];
    let m = palette[j.x] * w.x + palette[j.y] * w.y + palette[j.z] * w.z + palette[j.w] * w.w;
    skinned[i] = m * positions[i];
}
"""


class GpuSkinner:
    """Skins one mesh (4 influences per vertex) on the GPU, palette by palette."""

    def __init__(self, positions: np.ndarray, joints: np.ndarray, weights: np.ndarray) -> None:
        wgpu = require_wgpu()
        self._wgpu = wgpu
        adapter = wgpu.gpu.request_adapter_sync(power_preference="high-performance")
        if adapter is None:
            raise RuntimeError("wgpu found no adapter (install mesa-vulkan-drivers for lavapipe)")
        self.adapter_info = adapter.info
        self.device = adapter.request_device_sync()
        n = len(positions)
        self.count = n
        p = np.concatenate([np.asarray(positions, np.float32), np.ones((n, 1), np.float32)], 1)
        usage = wgpu.BufferUsage.STORAGE
        d = self.device
        self._buffers = [
            d.create_buffer_with_data(data=p.tobytes(), usage=usage),
            d.create_buffer_with_data(data=np.asarray(joints, np.uint32).tobytes(), usage=usage),
            d.create_buffer_with_data(data=np.asarray(weights, np.float32).tobytes(), usage=usage),
        ]
        self._out = d.create_buffer(size=n * 16, usage=usage | wgpu.BufferUsage.COPY_SRC)
        module = d.create_shader_module(code=SHADER)
        self._pipeline = d.create_compute_pipeline(
            layout="auto", compute={"module": module, "entry_point": "main"}
        )

    def skin(self, palette: np.ndarray) -> np.ndarray:
        """Skinned positions ``(v, 3)`` float32 for a palette ``(n, 4, 4)`` (row-major)."""
        wgpu, d = self._wgpu, self.device
        # WGSL matrices are column-major: upload each palette matrix transposed.
        cols = np.ascontiguousarray(np.transpose(np.asarray(palette, np.float32), (0, 2, 1)))
        pal = d.create_buffer_with_data(data=cols.tobytes(), usage=wgpu.BufferUsage.STORAGE)
        buffers = [*self._buffers, pal, self._out]
        group = d.create_bind_group(
            layout=self._pipeline.get_bind_group_layout(0),
            entries=[
                {"binding": i, "resource": {"buffer": b, "offset": 0, "size": b.size}}
                for i, b in enumerate(buffers)
            ],
        )
        enc = d.create_command_encoder()
        cpass = enc.begin_compute_pass()
        cpass.set_pipeline(self._pipeline)
        cpass.set_bind_group(0, group)
        cpass.dispatch_workgroups((self.count + 63) // 64)
        cpass.end()
        d.queue.submit([enc.finish()])
        out = np.frombuffer(d.queue.read_buffer(self._out), dtype=np.float32).reshape(-1, 4)
        return out[:, :3].copy()
