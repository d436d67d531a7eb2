/**
 * The wire messages of proto/rigstream/v1 (protobufjs, from the generated descriptor):
 * encode a `ClientMessage`, decode `ServerMessage` and `RenderResponse` into plain objects.
 * Field names are camelCase; 64-bit integers become numbers (ticks and ids stay far below
 * 2^53).
 */
import protobuf from "protobufjs/light.js";

import { descriptor } from "./proto_descriptor.js";

const root = protobuf.Root.fromJSON(descriptor as protobuf.INamespace);
const type = (name: string): protobuf.Type => root.lookupType(`rigstream.v1.${name}`);
const ServerMessageType = type("ServerMessage");
const ClientMessageType = type("ClientMessage");
const RenderResponseType = type("RenderResponse");
const toObject: protobuf.IConversionOptions = { longs: Number, enums: String, defaults: true, oneofs: true, arrays: true };

/** A transform on the wire. */
export interface WireTransform {
  translation?: { x: number; y: number; z: number } | null;
  rotation?: { x: number; y: number; z: number; w: number } | null;
  scale?: { x: number; y: number; z: number } | null;
}

/** One joint of a skeleton description. */
export interface WireJoint {
  name: string;
  parent: number;
  rest?: WireTransform | null;
  sourceIndex: number;
}

/** A skin: joint indices and column-major inverse bind matrices. */
export interface WireSkin {
  name: string;
  joints: number[];
  inverseBindMatrices: number[];
}

/** The morph targets of one mesh node. */
export interface WireMorphSet {
  joint: number;
  targetNames: string[];
  defaultWeights: number[];
}

/**
 * A character's skeleton, skins, morph sets and codec layout. A stream sends each skeleton in
 * full once, with its `skeletonId`; later characters of it carry only the id, the asset hash
 * and their codec layout.
 */
export interface SkeletonDescription {
  assetHash: string;
  joints: WireJoint[];
  skins: WireSkin[];
  morphSets: WireMorphSet[];
  codecLayout: Uint8Array;
  skeletonId: number;
}

/** A simulation event. */
export interface WireEvent {
  tick: number;
  subTick: number;
  characterId: number;
  layer: number;
  kind: string;
  clip: string;
  marker: string;
}

/** One tick's frame. */
export interface WireFrame {
  sceneId: string;
  tick: number;
  simTimeS: number;
  serverTimeUnixNs: number;
  characters: Array<{ characterId: number; payload: Uint8Array }>;
  events: WireEvent[];
  removedCharacters: number[];
  skippedTicks: number;
  /** Live characters of the frame and the pushed sample each shows (`LiveMark`). */
  live: Array<{ characterId: number; sequence: number; sentUnixNs: number }>;
}

/** A message from the server on a pose stream. */
export interface ServerMessage {
  message?: "ack" | "characterAdded" | "frame" | "close";
  ack?: { sceneId: string; tickRateHz: number; rateDivisor: number; profile: string };
  characterAdded?: { characterId: number; skeleton: SkeletonDescription; codedJoints: number[] };
  frame?: WireFrame;
  close?: { code: number; reason: string };
}

/** A subscription request. */
export interface SubscribeRequest {
  sceneId?: string;
  characterIds?: number[];
  rateDivisor?: number;
  profile?: "PROFILE_EXACT" | "PROFILE_PREVIEW" | "PROFILE_RAW" | "PROFILE_CROWD";
  joints?: string[];
  events?: boolean;
}

/** A server-rendered frame. */
export interface RenderResponse {
  tick: number;
  width: number;
  height: number;
  format: string;
  image: Uint8Array;
  adapter: string;
  skipped: number;
}

/** Decodes a pose-stream message (throws on malformed bytes). */
export function decodeServerMessage(bytes: Uint8Array): ServerMessage {
  return ServerMessageType.toObject(ServerMessageType.decode(bytes), toObject) as ServerMessage;
}

/** Decodes a frame-stream message (throws on malformed bytes). */
export function decodeRenderResponse(bytes: Uint8Array): RenderResponse {
  return RenderResponseType.toObject(RenderResponseType.decode(bytes), toObject) as RenderResponse;
}

/** Encodes `ClientMessage{subscribe}`. */
export function encodeSubscribe(req: SubscribeRequest): Uint8Array {
  const msg = ClientMessageType.fromObject({ subscribe: req });
  return ClientMessageType.encode(msg).finish();
}

/** Encodes `ClientMessage{resync}`: ask for keyframes after a gap. */
export function encodeResync(): Uint8Array {
  return ClientMessageType.encode(ClientMessageType.fromObject({ resync: {} })).finish();
}
