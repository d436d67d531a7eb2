/**
 * rigstream browser client: the pose-stream decoder (bit-exact with the Rust and Python
 * decoders), the wire messages, pose maths, a reconnecting WebSocket subscription with views
 * (a camera and a byte budget, paced to 10 a second) and the JSON control API. The viewer
 * (`viewer/`) builds on these.
 */
export { CodecError, Decoder, decodeStream, parseLayout } from "./codec.js";
export type { Layout, NodeLayout, Pose, Profile, Result, Stream } from "./codec.js";
export { ApiError, ControlClient } from "./control.js";
export type { AssetSummary, BakeRequest, BakeResult, MocapFilter, SceneInfo } from "./control.js";
export { modelMatrices, mul4, skinPalette, trsMatrix } from "./pose.js";
export { decodeRenderResponse, decodeServerMessage, encodeResync, encodeSubscribe } from "./proto.js";
export type { RenderResponse, ServerMessage, SkeletonDescription, SubscribeRequest } from "./proto.js";
export { FrameDecoder, PoseStream, edgeUrls, skeletonOf } from "./stream.js";
export type { CharacterPose, PoseFrame, PoseStreamOptions, Skeleton, StreamStatus } from "./stream.js";
export { MAX_BUDGET_BYTES_PER_S, MIN_BUDGET_BYTES_PER_S, VIEW_UPDATES_PER_S, ViewPacer, checkView, encodeView, lookAt } from "./view.js";
export type { PacerClock, View, ViewCamera, ViewRejected } from "./view.js";
