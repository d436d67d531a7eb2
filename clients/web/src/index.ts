/** rigstream browser client. This release holds the pose-stream decoder. */
export { CodecError, Decoder, decodeStream } from "./codec.js";
export type { Layout, NodeLayout, Pose, Profile, Result, Stream } from "./codec.js";
