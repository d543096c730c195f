//! `team-comms decode`: one JSON object per packet, every field named.
//!
//! Kinds: `control` (`RGme`, what robots receive), `monitor` (`RGTD`, the GameController's
//! true-state view: same layout, decoded for inspection, never acted on), `status` (`RGrt`),
//! `team_message` (refsense's `RF`). Control packets of both leagues (SPL v18, HSL v19) decode
//! with the same keys; `league`, `stopped` (HSL) and the players' `warnings`/`cautions` (HSL)
//! are there for both, `competition_phase` is null in HSL packets and `competition_type` is
//! the HSL's division (`small`, `middle`, `large`).

use refsense_spl::{
    ControlKind, ControlPacket, League, StatusPacket, TeamInfo, TeamMessage, TimeReference,
    Variant, parse_control_any,
};
use serde_json::{Value, json};

/// Decodes one packet, telling what is wrong when it is not valid. Control packets are read in
/// `league`'s layout, or, with `None`, in the layout of the league their version names.
pub fn decode_packet(bytes: &[u8], league: Option<League>) -> Result<Value, String> {
    let league = league.unwrap_or_else(|| {
        bytes
            .get(4)
            .and_then(|&v| League::from_control_version(v))
            .unwrap_or_default()
    });
    match bytes.get(..2) {
        Some(b"RG") => match bytes.get(..4) {
            Some(b"RGme") | Some(b"RGTD") => parse_control_any(bytes, league)
                .map(|p| control_json(&p))
                .map_err(|e| format!("invalid control packet: {e}")),
            Some(b"RGrt") => StatusPacket::parse(bytes)
                .map(|s| status_json(&s))
                .map_err(|e| format!("invalid status packet: {e}")),
            _ => Err(format!("unknown packet header {:?}", header(bytes))),
        },
        Some(b"RF") => TeamMessage::parse(bytes)
            .map(|m| team_json(&m))
            .map_err(|e| format!("invalid team message: {e}")),
        _ => Err(format!(
            "unknown packet ({} bytes, header {:?}): not a control (RGme/RGTD), status (RGrt) or \
             team (RF) packet",
            bytes.len(),
            header(bytes)
        )),
    }
}

fn header(bytes: &[u8]) -> String {
    String::from_utf8_lossy(&bytes[..bytes.len().min(4)]).into_owned()
}

fn control_json(p: &ControlPacket) -> Value {
    json!({
        "kind": match p.kind { ControlKind::Robots => "control", ControlKind::Monitor => "monitor" },
        "header": match p.kind { ControlKind::Robots => "RGme", ControlKind::Monitor => "RGTD" },
        "league": p.league().name(),
        "version": p.version(),
        "packet_number": p.packet_number,
        "players_per_team": p.players_per_team,
        "competition_phase": match p.variant {
            Variant::Spl2025 { competition_phase, .. } => Some(competition_phase.name()),
            Variant::Hsl2026 { .. } => None,
        },
        "competition_type": match p.variant {
            Variant::Spl2025 { competition_type, .. } => competition_type.name(),
            Variant::Hsl2026 { division, .. } => division.name(),
        },
        "stopped": p.stopped(),
        "game_phase": p.game_phase.name(),
        "state": p.state.name(),
        "set_play": p.set_play.name(),
        "set_play_code": p.set_play.wire_code(p.league()),
        "first_half": p.first_half,
        "kicking_team": p.kicking_team,
        "kicking_team_hidden_or_none": p.kicking_team == refsense_spl::KICKING_TEAM_NONE,
        "secs_remaining": p.secs_remaining,
        "secondary_time": p.secondary_time,
        "teams": p.teams.iter().map(|t| team_info_json(t, p.league())).collect::<Vec<_>>(),
    })
}

fn team_info_json(t: &TeamInfo, league: League) -> Value {
    json!({
        "team_number": t.team_number,
        "field_player_colour": t.field_player_colour.name(),
        "goalkeeper_colour": t.goalkeeper_colour.name(),
        "goalkeeper": t.goalkeeper,
        "score": t.score,
        "penalty_shot": t.penalty_shot,
        "single_shots": t.single_shots,
        "message_budget": t.message_budget,
        "players": t.players.iter().enumerate().map(|(i, p)| json!({
            "number": i + 1,
            "penalty": p.penalty.name(),
            "penalty_code": p.penalty.wire_code(league),
            "secs_till_unpenalised": p.secs_till_unpenalised,
            "warnings": p.warnings,
            "cautions": p.cautions,
        })).collect::<Vec<_>>(),
    })
}

fn status_json(s: &StatusPacket) -> Value {
    json!({
        "kind": "status",
        "header": "RGrt",
        "version": refsense_spl::STATUS_VERSION,
        "player_number": s.player_number,
        "team_number": s.team_number,
        "fallen": s.fallen,
        "pose": { "x_mm": s.pose[0], "y_mm": s.pose[1], "theta_rad": s.pose[2] },
        "ball_age_s": s.ball_age_s,
        "ball_mm": { "x": s.ball_mm[0], "y": s.ball_mm[1] },
    })
}

fn team_json(m: &TeamMessage) -> Value {
    json!({
        "kind": "team_message",
        "version": refsense_spl::TEAM_MESSAGE_VERSION,
        "player_number": m.player_number,
        "team_number": m.team_number,
        "counter": m.counter,
        "time_reference": match m.time_reference {
            TimeReference::GcPacket(n) => json!({ "gc_packet": n }),
            TimeReference::SendTime => json!("send_time"),
        },
        "whistle": m.whistle.map(|w| json!({
            "offset_ms": w.offset_ms,
            "confidence": w.confidence,
            "channels_voted": w.channels_voted,
            "channels_used": w.channels_used,
            "source": w.source.map(|src| json!({
                "x_mm": src.x_mm,
                "y_mm": src.y_mm,
                "bearing_mrad": src.bearing_mrad,
                "distance_m": src.distance_m(),
                "confidence": src.confidence(),
                "rivals_mrad": src
                    .rivals_mrad
                    .iter()
                    .filter(|&&r| r != refsense_spl::NO_RIVAL)
                    .collect::<Vec<_>>(),
            })),
        })),
        "gesture": m.gesture.map(|g| json!({
            "offset_ms": g.offset_ms,
            "probability": g.probability,
            "kind": g.kind.name(),
        })),
        "status": m.status.map(|s| json!({
            "pose_x_mm": s.pose_x_mm,
            "pose_y_mm": s.pose_y_mm,
            "pose_theta_mrad": s.pose_theta_mrad,
            "fallen": s.fallen,
            "ball_age_ds": s.ball_age_ds,
        })),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn control_packet_decodes_with_named_fields() {
        let mut p = ControlPacket::new_game(24, 5, 7);
        p.teams[1].players[1].penalty = refsense_spl::Penalty::IllegalMotionInStandby;
        let v = decode_packet(&p.encode().unwrap(), None).unwrap();
        assert_eq!(v["league"], "spl-2025");
        assert_eq!(v["competition_phase"], "round_robin");
        assert_eq!(v["stopped"], false);
        assert_eq!(v["kind"], "control");
        assert_eq!(v["state"], "initial");
        assert_eq!(v["set_play"], "none");
        assert_eq!(v["teams"][0]["team_number"], 24);
        assert_eq!(v["teams"][0]["message_budget"], 1200);
        assert_eq!(
            v["teams"][1]["players"][1]["penalty"],
            "illegal_motion_in_standby"
        );
        assert_eq!(v["teams"][1]["players"][19]["penalty"], "substitute");
    }

    #[test]
    fn a_team_messages_whistle_source_decodes_with_its_rival_bearings() {
        let m = refsense_spl::TeamMessage::largest();
        let v = decode_packet(&m.encode().unwrap(), None).unwrap();
        let src = &v["whistle"]["source"];
        assert_eq!(src["bearing_mrad"], 3142);
        assert_eq!(src["rivals_mrad"], serde_json::json!([-3142, 3142]));
        let mut none = m;
        none.whistle
            .as_mut()
            .unwrap()
            .source
            .as_mut()
            .unwrap()
            .rivals_mrad = [refsense_spl::NO_RIVAL; 2];
        let v = decode_packet(&none.encode().unwrap(), None).unwrap();
        assert_eq!(v["whistle"]["source"]["rivals_mrad"], serde_json::json!([]));
    }

    #[test]
    fn garbage_gets_a_reason() {
        let e = decode_packet(b"hello", None).unwrap_err();
        assert!(e.contains("unknown packet"), "{e}");
        let e = decode_packet(&[b'R', b'G', b'm', b'e', 18], None).unwrap_err();
        assert!(e.contains("wrong length"), "{e}");
    }

    #[test]
    fn both_leagues_decode_with_the_same_keys() {
        let mut p = ControlPacket::new_game_in(League::Hsl2026, 24, 5, 7);
        p.state = refsense_spl::State::Playing;
        p.set_play = refsense_spl::SetPlay::ThrowIn;
        p.variant = Variant::Hsl2026 {
            division: refsense_spl::Division::Middle,
            stopped: true,
        };
        let hsl = decode_packet(&p.encode().unwrap(), None).unwrap();
        let spl =
            decode_packet(&ControlPacket::new_game(24, 5, 7).encode().unwrap(), None).unwrap();
        let keys = |v: &Value| v.as_object().unwrap().keys().cloned().collect::<Vec<_>>();
        assert_eq!(keys(&hsl), keys(&spl));
        assert_eq!(
            keys(&hsl["teams"][0]["players"][0]),
            keys(&spl["teams"][0]["players"][0])
        );
        assert_eq!(hsl["league"], "hsl-2026");
        assert_eq!(hsl["version"], 19);
        assert_eq!(hsl["stopped"], true);
        assert_eq!(hsl["competition_type"], "middle");
        assert_eq!(hsl["competition_phase"], Value::Null);
        assert_eq!(
            (hsl["set_play"].clone(), hsl["set_play_code"].clone()),
            ("throw_in".into(), 4.into())
        );
        assert_eq!(hsl["teams"][0]["message_budget"], 12000);
        assert_eq!(hsl["teams"][1]["players"][19]["penalty_code"], 11);
        // A league named on the command line refuses the other one's packets by name.
        let e = decode_packet(&p.encode().unwrap(), Some(League::Spl2025)).unwrap_err();
        assert!(e.contains("version 19") && e.contains("spl-2025"), "{e}");
    }
}
