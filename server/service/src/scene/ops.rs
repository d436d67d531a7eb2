//! A scene's journaled operations: the requests exactly as clients sent them, how a journal
//! row stores one (`kind` + protobuf body), and what applying one answers.

use prost::Message;
use rigstream_proto::v1 as pb;

use crate::error::{Result, ServiceError};

/// A journaled operation on a scene: the request exactly as the client sent it.
#[derive(Debug, Clone, PartialEq)]
pub enum Op {
    /// Controller commands.
    Commands(pb::CommandRequest),
    /// Spawn a character.
    Spawn(pb::SpawnCharacterRequest),
    /// Despawn a character.
    Despawn(pb::DespawnCharacterRequest),
    /// Pause, step, seek, tick rate.
    Control(pb::SceneControlRequest),
    /// Replace the scene's content with a scenario (the clock restarts at 0).
    Scenario(pb::RunScenarioRequest),
    /// One message of a live push stream, `scene_id` and `character_id` filled in.
    Live(pb::PushPosesRequest),
}

impl Op {
    /// The journal row's `kind`.
    pub fn kind(&self) -> &'static str {
        match self {
            Op::Commands(_) => "commands",
            Op::Spawn(_) => "spawn",
            Op::Despawn(_) => "despawn",
            Op::Control(_) => "control",
            Op::Scenario(_) => "scenario",
            Op::Live(_) => "live",
        }
    }

    /// The journal row's body: the request's protobuf encoding.
    pub fn encode(&self) -> Vec<u8> {
        match self {
            Op::Commands(m) => m.encode_to_vec(),
            Op::Spawn(m) => m.encode_to_vec(),
            Op::Despawn(m) => m.encode_to_vec(),
            Op::Control(m) => m.encode_to_vec(),
            Op::Scenario(m) => m.encode_to_vec(),
            Op::Live(m) => m.encode_to_vec(),
        }
    }

    /// The operation a journal row stored.
    pub fn decode(kind: &str, body: &[u8]) -> Result<Op> {
        let e = |e: prost::DecodeError| ServiceError::Internal(format!("journal row: {e}"));
        Ok(match kind {
            "commands" => Op::Commands(pb::CommandRequest::decode(body).map_err(e)?),
            "spawn" => Op::Spawn(pb::SpawnCharacterRequest::decode(body).map_err(e)?),
            "despawn" => Op::Despawn(pb::DespawnCharacterRequest::decode(body).map_err(e)?),
            "control" => Op::Control(pb::SceneControlRequest::decode(body).map_err(e)?),
            "scenario" => Op::Scenario(pb::RunScenarioRequest::decode(body).map_err(e)?),
            "live" => Op::Live(pb::PushPosesRequest::decode(body).map_err(e)?),
            other => {
                return Err(ServiceError::Internal(format!(
                    "journal row of unknown kind `{other}`"
                )));
            }
        })
    }

    /// The client's idempotency key (empty: none).
    pub(super) fn idempotency_key(&self) -> &str {
        match self {
            Op::Commands(m) => &m.idempotency_key,
            Op::Spawn(m) => &m.idempotency_key,
            Op::Despawn(m) => &m.idempotency_key,
            Op::Control(m) => &m.idempotency_key,
            Op::Scenario(m) => &m.idempotency_key,
            // A push stream's messages are told apart by their sample numbers.
            Op::Live(_) => "",
        }
    }
}

/// What an operation did, beyond its response.
#[derive(Debug, PartialEq, Eq)]
pub(super) struct Outcome {
    /// The tick it applies at.
    pub tick: u64,
    /// Spawned character.
    pub character: Option<u32>,
    /// Ticks to run now: a step's, or what a seek has left to reach its tick.
    pub advance: u64,
}

impl Outcome {
    /// The encoded response: a `SpawnCharacterResponse` for a spawn, an `Ack` otherwise.
    pub fn response_bytes(&self, seq: u64) -> Vec<u8> {
        let ack = pb::Ack {
            tick: self.tick,
            journal_seq: seq,
        };
        match self.character {
            Some(id) => pb::SpawnCharacterResponse {
                character_id: u64::from(id),
                ack: Some(ack),
            }
            .encode_to_vec(),
            None => ack.encode_to_vec(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_operation_round_trips_through_its_journal_row() {
        let ops = [
            Op::Commands(pb::CommandRequest {
                idempotency_key: "k1".into(),
                at_tick: 7,
                ..Default::default()
            }),
            Op::Spawn(pb::SpawnCharacterRequest {
                asset_hash: "ab".repeat(32),
                ..Default::default()
            }),
            Op::Despawn(pb::DespawnCharacterRequest {
                character_id: 3,
                ..Default::default()
            }),
            Op::Control(pb::SceneControlRequest {
                action: Some(pb::scene_control_request::Action::Step(4)),
                ..Default::default()
            }),
            Op::Scenario(pb::RunScenarioRequest {
                scenario: "[scene]\n".into(),
                ..Default::default()
            }),
            Op::Live(pb::PushPosesRequest {
                scene_id: "s".into(),
                character_id: 2,
                samples: vec![pb::LiveSample {
                    sequence: 9,
                    rotations: vec![0.0, 0.0, 0.0, 1.0],
                    ..Default::default()
                }],
                ..Default::default()
            }),
        ];
        for op in ops {
            let back = Op::decode(op.kind(), &op.encode()).unwrap();
            assert_eq!(back, op);
        }
        assert!(Op::decode("teleport", &[]).is_err());
        assert!(Op::decode("spawn", &[0xff, 0xff]).is_err());
    }

    #[test]
    fn a_spawn_answers_with_its_character() {
        let o = Outcome {
            tick: 5,
            character: Some(9),
            advance: 0,
        };
        let r = pb::SpawnCharacterResponse::decode(o.response_bytes(2).as_slice()).unwrap();
        assert_eq!(r.character_id, 9);
        assert_eq!(r.ack.unwrap().journal_seq, 2);
    }
}
