//! The robot's status packet to the GameController (`RoboCupGameControlReturnData`, `RGrt`,
//! v4, 32 bytes).

use crate::{MAX_NUM_PLAYERS, f32_le};

pub const STATUS_HEADER: [u8; 4] = *b"RGrt";
pub const STATUS_VERSION: u8 = 4;
pub const STATUS_PACKET_SIZE: usize = 32;

/// Why a status packet was rejected (the same checks the GameController makes).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StatusError {
    #[error("wrong length: {got} bytes, a status packet has {STATUS_PACKET_SIZE}")]
    WrongLength { got: usize },
    #[error("wrong header {got:?}, expected \"RGrt\"")]
    WrongHeader { got: [u8; 4] },
    #[error("unsupported version {got}, expected {STATUS_VERSION}")]
    WrongVersion { got: u8 },
    #[error("invalid player number {got}, expected 1..=20")]
    InvalidPlayer { got: u8 },
    #[error("invalid fallen value {got}, expected 0 or 1")]
    InvalidFallen { got: u8 },
    #[error("{field} is not a finite number ({value})")]
    NotFinite { field: &'static str, value: f32 },
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StatusPacket {
    /// 1..=20.
    pub player_number: u8,
    pub team_number: u8,
    pub fallen: bool,
    /// x mm, y mm, theta rad, in the robot's field frame.
    pub pose: [f32; 3],
    /// Seconds since the ball was last seen, -1 = never.
    pub ball_age_s: f32,
    /// Ball position relative to the robot, mm.
    pub ball_mm: [f32; 2],
}

impl StatusPacket {
    /// The 32 bytes the GameController expects, or the reason it would reject them.
    pub fn encode(&self) -> Result<[u8; STATUS_PACKET_SIZE], StatusError> {
        self.validate()?;
        let mut b = [0u8; STATUS_PACKET_SIZE];
        b[..4].copy_from_slice(&STATUS_HEADER);
        b[4] = STATUS_VERSION;
        b[5] = self.player_number;
        b[6] = self.team_number;
        b[7] = u8::from(self.fallen);
        let floats = [
            self.pose[0],
            self.pose[1],
            self.pose[2],
            self.ball_age_s,
            self.ball_mm[0],
            self.ball_mm[1],
        ];
        for (i, v) in floats.iter().enumerate() {
            b[8 + 4 * i..12 + 4 * i].copy_from_slice(&v.to_le_bytes());
        }
        Ok(b)
    }

    pub fn parse(bytes: &[u8]) -> Result<StatusPacket, StatusError> {
        if bytes.len() != STATUS_PACKET_SIZE {
            return Err(StatusError::WrongLength { got: bytes.len() });
        }
        let header = [bytes[0], bytes[1], bytes[2], bytes[3]];
        if header != STATUS_HEADER {
            return Err(StatusError::WrongHeader { got: header });
        }
        if bytes[4] != STATUS_VERSION {
            return Err(StatusError::WrongVersion { got: bytes[4] });
        }
        let fallen = match bytes[7] {
            0 => false,
            1 => true,
            got => return Err(StatusError::InvalidFallen { got }),
        };
        let packet = StatusPacket {
            player_number: bytes[5],
            team_number: bytes[6],
            fallen,
            pose: [f32_le(bytes, 8), f32_le(bytes, 12), f32_le(bytes, 16)],
            ball_age_s: f32_le(bytes, 20),
            ball_mm: [f32_le(bytes, 24), f32_le(bytes, 28)],
        };
        packet.validate()?;
        Ok(packet)
    }

    fn validate(&self) -> Result<(), StatusError> {
        if self.player_number == 0 || usize::from(self.player_number) > MAX_NUM_PLAYERS {
            return Err(StatusError::InvalidPlayer {
                got: self.player_number,
            });
        }
        let fields = [
            ("pose.x", self.pose[0]),
            ("pose.y", self.pose[1]),
            ("pose.theta", self.pose[2]),
            ("ballAge", self.ball_age_s),
            ("ball.x", self.ball_mm[0]),
            ("ball.y", self.ball_mm[1]),
        ];
        // The GameController only rejects NaN; infinities are rejected here too, since no
        // robot can mean them.
        for (field, value) in fields {
            if !value.is_finite() {
                return Err(StatusError::NotFinite { field, value });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> StatusPacket {
        StatusPacket {
            player_number: 3,
            team_number: 24,
            fallen: false,
            pose: [1000.0, -500.0, 0.5],
            ball_age_s: 2.5,
            ball_mm: [300.0, 100.0],
        }
    }

    #[test]
    fn status_round_trips() {
        let b = sample().encode().unwrap();
        assert_eq!(StatusPacket::parse(&b), Ok(sample()));
    }

    #[test]
    fn rejects_what_the_gamecontroller_rejects() {
        let b = sample().encode().unwrap();
        assert!(matches!(
            StatusPacket::parse(&b[..31]),
            Err(StatusError::WrongLength { got: 31 })
        ));
        let bad = |at: usize, v: u8| {
            let mut c = b;
            c[at] = v;
            StatusPacket::parse(&c)
        };
        assert!(matches!(bad(0, b'X'), Err(StatusError::WrongHeader { .. })));
        assert_eq!(bad(4, 3), Err(StatusError::WrongVersion { got: 3 }));
        assert_eq!(bad(5, 0), Err(StatusError::InvalidPlayer { got: 0 }));
        assert_eq!(bad(5, 21), Err(StatusError::InvalidPlayer { got: 21 }));
        assert_eq!(bad(7, 2), Err(StatusError::InvalidFallen { got: 2 }));
        let mut nan = sample();
        nan.pose[2] = f32::NAN;
        assert!(matches!(
            nan.encode(),
            Err(StatusError::NotFinite {
                field: "pose.theta",
                ..
            })
        ));
    }
}
