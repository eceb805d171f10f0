//! VISCA over IP, the protocol of broadcast PTZ cameras: the datagram header, the commands
//! and inquiries pitchcam uses, and the replies, each with a parser and an encoder.
//!
//! A datagram is an 8-byte header (payload type, payload length, both big-endian 16-bit, and
//! a big-endian 32-bit sequence number) followed by a VISCA message of 1 to 16 bytes, sent
//! over UDP (port 52381 by default). Messages to camera 1 start `81`, replies from it `90`,
//! and every message ends `FF`. Byte values follow Sony's published VISCA command tables.
//!
//! Only the protocol lives here: the driver and the simulated head's endpoint build on it.

/// The UDP port cameras listen on.
pub const DEFAULT_PORT: u16 = 52381;
/// Header bytes before the message.
pub const HEADER_LEN: usize = 8;
/// The longest VISCA message a datagram may carry.
pub const MAX_PAYLOAD: usize = 16;

/// What a datagram carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PayloadType {
    Command,
    Inquiry,
    Reply,
    DeviceSetting,
    Control,
    ControlReply,
}

impl PayloadType {
    pub const fn code(self) -> u16 {
        match self {
            PayloadType::Command => 0x0100,
            PayloadType::Inquiry => 0x0110,
            PayloadType::Reply => 0x0111,
            PayloadType::DeviceSetting => 0x0120,
            PayloadType::Control => 0x0200,
            PayloadType::ControlReply => 0x0201,
        }
    }

    pub const fn from_code(code: u16) -> Option<Self> {
        match code {
            0x0100 => Some(PayloadType::Command),
            0x0110 => Some(PayloadType::Inquiry),
            0x0111 => Some(PayloadType::Reply),
            0x0120 => Some(PayloadType::DeviceSetting),
            0x0200 => Some(PayloadType::Control),
            0x0201 => Some(PayloadType::ControlReply),
            _ => None,
        }
    }
}

/// Why a datagram or a message could not be read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ParseError {
    #[error("datagram of {0} bytes is shorter than the 8-byte header")]
    Short(usize),
    #[error("unknown payload type {0:#06x}")]
    UnknownType(u16),
    #[error("the header says {declared} payload bytes, the datagram has {actual}")]
    LengthMismatch { declared: usize, actual: usize },
    #[error("a payload of {0} bytes (1 to 16 allowed)")]
    BadLength(usize),
    #[error("the message does not end with FF")]
    NoTerminator,
    #[error("the message is not addressed to camera 1 (first byte {0:#04x})")]
    Address(u8),
    #[error("unknown or malformed message")]
    Syntax,
}

impl ParseError {
    /// The VISCA error code a camera replies with (`z0 6y ee FF`).
    pub const fn error_code(self) -> ErrorCode {
        match self {
            ParseError::LengthMismatch { .. } | ParseError::BadLength(_) => {
                ErrorCode::MessageLength
            }
            _ => ErrorCode::Syntax,
        }
    }
}

/// A datagram, its message borrowed from the bytes it was read from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Datagram<'a> {
    pub payload_type: PayloadType,
    pub sequence: u32,
    pub payload: &'a [u8],
}

impl<'a> Datagram<'a> {
    /// Reads a datagram: header, declared length against the bytes, payload size.
    pub fn parse(bytes: &'a [u8]) -> Result<Self, ParseError> {
        if bytes.len() < HEADER_LEN {
            return Err(ParseError::Short(bytes.len()));
        }
        let code = u16::from_be_bytes([bytes[0], bytes[1]]);
        let payload_type = PayloadType::from_code(code).ok_or(ParseError::UnknownType(code))?;
        let declared = u16::from_be_bytes([bytes[2], bytes[3]]) as usize;
        let sequence = u32::from_be_bytes([bytes[4], bytes[5], bytes[6], bytes[7]]);
        let payload = &bytes[HEADER_LEN..];
        if declared != payload.len() {
            return Err(ParseError::LengthMismatch {
                declared,
                actual: payload.len(),
            });
        }
        if payload.is_empty() || payload.len() > MAX_PAYLOAD {
            return Err(ParseError::BadLength(payload.len()));
        }
        Ok(Self {
            payload_type,
            sequence,
            payload,
        })
    }

    /// The datagram's bytes.
    pub fn encode(payload_type: PayloadType, sequence: u32, payload: &[u8]) -> Vec<u8> {
        let mut out = Vec::with_capacity(HEADER_LEN + payload.len());
        out.extend_from_slice(&payload_type.code().to_be_bytes());
        out.extend_from_slice(&(payload.len() as u16).to_be_bytes());
        out.extend_from_slice(&sequence.to_be_bytes());
        out.extend_from_slice(payload);
        out
    }
}

/// A pan direction, as the drive command codes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pan {
    Left,
    Right,
    Stop,
}

/// A tilt direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tilt {
    Up,
    Down,
    Stop,
}

/// Fastest pan and tilt speed codes (`VV` 01-18, `WW` 01-17 on Sony's tables).
pub const MAX_PAN_SPEED: u8 = 0x18;
pub const MAX_TILT_SPEED: u8 = 0x17;
/// Zoom's variable speeds, 0 (slow) to 7.
pub const MAX_ZOOM_SPEED: u8 = 7;

/// The commands pitchcam sends and its endpoint answers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    /// `81 01 06 01 VV WW XX YY FF`.
    PanTiltDrive {
        pan_speed: u8,
        tilt_speed: u8,
        pan: Pan,
        tilt: Tilt,
    },
    /// `81 01 06 02 VV WW 0Y 0Y 0Y 0Y 0Z 0Z 0Z 0Z FF`: pan and tilt positions, signed 16-bit
    /// in nibbles.
    AbsolutePosition {
        pan_speed: u8,
        tilt_speed: u8,
        pan: i16,
        tilt: i16,
    },
    /// `81 01 06 03 ...`: as absolute, relative to where the head is.
    RelativePosition {
        pan_speed: u8,
        tilt_speed: u8,
        pan: i16,
        tilt: i16,
    },
    /// `81 01 06 04 FF`.
    Home,
    /// `81 01 04 07 00 FF`.
    ZoomStop,
    /// `81 01 04 07 02 FF` (standard speed) or `2p` (variable, p 0-7).
    ZoomTele(Option<u8>),
    /// `81 01 04 07 03 FF` or `3p`.
    ZoomWide(Option<u8>),
    /// `81 01 04 47 0p 0q 0r 0s FF`: the zoom position, 16-bit in nibbles.
    ZoomDirect(u16),
    /// `81 01 04 3F 00 pp FF`.
    PresetReset(u8),
    /// `81 01 04 3F 01 pp FF`.
    PresetSet(u8),
    /// `81 01 04 3F 02 pp FF`.
    PresetRecall(u8),
    /// `81 01 00 01 FF` (or broadcast, `88 01 00 01 FF`).
    InterfaceClear,
    /// `81 01 7E 01 0A 00 0p FF`: the tally lamp, on (p = 2) or off (3).
    Tally(bool),
}

/// The inquiries pitchcam sends and its endpoint answers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Inquiry {
    /// `81 09 06 12 FF`; answered `90 50 0w 0w 0w 0w 0z 0z 0z 0z FF`.
    PanTiltPosition,
    /// `81 09 04 47 FF`; answered `90 50 0p 0q 0r 0s FF`.
    ZoomPosition,
    /// `81 09 04 00 FF`; answered `90 50 02 FF` (on) or `03` (standby).
    Power,
    /// `81 09 04 38 FF`; answered `90 50 02 FF` (auto) or `03` (manual).
    FocusMode,
}

/// A VISCA message to a camera.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Message {
    Command(Command),
    Inquiry(Inquiry),
}

pub fn nibbles(value: u16) -> [u8; 4] {
    [
        (value >> 12) as u8 & 0x0F,
        (value >> 8) as u8 & 0x0F,
        (value >> 4) as u8 & 0x0F,
        value as u8 & 0x0F,
    ]
}

pub fn from_nibbles(bytes: &[u8]) -> Option<u16> {
    if bytes.len() != 4 || bytes.iter().any(|b| b & 0xF0 != 0) {
        return None;
    }
    Some(bytes.iter().fold(0u16, |v, b| (v << 4) | u16::from(*b)))
}

fn pan_code(pan: Pan) -> u8 {
    match pan {
        Pan::Left => 0x01,
        Pan::Right => 0x02,
        Pan::Stop => 0x03,
    }
}

fn tilt_code(tilt: Tilt) -> u8 {
    match tilt {
        Tilt::Up => 0x01,
        Tilt::Down => 0x02,
        Tilt::Stop => 0x03,
    }
}

impl Message {
    /// The message's bytes, `81 ... FF`.
    pub fn encode(&self) -> Vec<u8> {
        let mut m = vec![0x81];
        match *self {
            Message::Command(c) => {
                m.push(0x01);
                match c {
                    Command::PanTiltDrive {
                        pan_speed,
                        tilt_speed,
                        pan,
                        tilt,
                    } => m.extend([
                        0x06,
                        0x01,
                        pan_speed,
                        tilt_speed,
                        pan_code(pan),
                        tilt_code(tilt),
                    ]),
                    Command::AbsolutePosition {
                        pan_speed,
                        tilt_speed,
                        pan,
                        tilt,
                    }
                    | Command::RelativePosition {
                        pan_speed,
                        tilt_speed,
                        pan,
                        tilt,
                    } => {
                        let kind = if matches!(c, Command::AbsolutePosition { .. }) {
                            0x02
                        } else {
                            0x03
                        };
                        m.extend([0x06, kind, pan_speed, tilt_speed]);
                        m.extend(nibbles(pan as u16));
                        m.extend(nibbles(tilt as u16));
                    }
                    Command::Home => m.extend([0x06, 0x04]),
                    Command::ZoomStop => m.extend([0x04, 0x07, 0x00]),
                    Command::ZoomTele(speed) => {
                        m.extend([0x04, 0x07, speed.map_or(0x02, |p| 0x20 | (p & 0x07))]);
                    }
                    Command::ZoomWide(speed) => {
                        m.extend([0x04, 0x07, speed.map_or(0x03, |p| 0x30 | (p & 0x07))]);
                    }
                    Command::ZoomDirect(position) => {
                        m.extend([0x04, 0x47]);
                        m.extend(nibbles(position));
                    }
                    Command::PresetReset(p) => m.extend([0x04, 0x3F, 0x00, p]),
                    Command::PresetSet(p) => m.extend([0x04, 0x3F, 0x01, p]),
                    Command::PresetRecall(p) => m.extend([0x04, 0x3F, 0x02, p]),
                    Command::InterfaceClear => m.extend([0x00, 0x01]),
                    Command::Tally(on) => {
                        m.extend([0x7E, 0x01, 0x0A, 0x00, if on { 0x02 } else { 0x03 }]);
                    }
                }
            }
            Message::Inquiry(i) => {
                m.push(0x09);
                m.extend(match i {
                    Inquiry::PanTiltPosition => [0x06, 0x12],
                    Inquiry::ZoomPosition => [0x04, 0x47],
                    Inquiry::Power => [0x04, 0x00],
                    Inquiry::FocusMode => [0x04, 0x38],
                });
            }
        }
        m.push(0xFF);
        m
    }

    /// Reads a message to camera 1 (or the broadcast interface clear).
    pub fn parse(m: &[u8]) -> Result<Self, ParseError> {
        if m.is_empty() || m.len() > MAX_PAYLOAD {
            return Err(ParseError::BadLength(m.len()));
        }
        if m[m.len() - 1] != 0xFF {
            return Err(ParseError::NoTerminator);
        }
        if m == [0x88, 0x01, 0x00, 0x01, 0xFF] {
            return Ok(Message::Command(Command::InterfaceClear));
        }
        if m[0] != 0x81 {
            return Err(ParseError::Address(m[0]));
        }
        let body = &m[1..m.len() - 1];
        let speed_ok =
            |v: u8, w: u8| (1..=MAX_PAN_SPEED).contains(&v) && (1..=MAX_TILT_SPEED).contains(&w);
        // A stopped axis may carry speed 0 (visca-over-ip sends it so).
        let drive_ok = |speed: u8, direction: u8, max: u8| {
            (1..=max).contains(&speed) || (speed == 0 && direction == 0x03)
        };
        let command = |c| Ok(Message::Command(c));
        match body {
            [0x01, 0x06, 0x01, v, w, x, y]
                if drive_ok(*v, *x, MAX_PAN_SPEED) && drive_ok(*w, *y, MAX_TILT_SPEED) =>
            {
                let pan = match x {
                    0x01 => Pan::Left,
                    0x02 => Pan::Right,
                    0x03 => Pan::Stop,
                    _ => return Err(ParseError::Syntax),
                };
                let tilt = match y {
                    0x01 => Tilt::Up,
                    0x02 => Tilt::Down,
                    0x03 => Tilt::Stop,
                    _ => return Err(ParseError::Syntax),
                };
                command(Command::PanTiltDrive {
                    pan_speed: *v,
                    tilt_speed: *w,
                    pan,
                    tilt,
                })
            }
            [0x01, 0x06, kind @ (0x02 | 0x03), v, w, rest @ ..]
                if rest.len() == 8 && speed_ok(*v, *w) =>
            {
                let pan = from_nibbles(&rest[..4]).ok_or(ParseError::Syntax)? as i16;
                let tilt = from_nibbles(&rest[4..]).ok_or(ParseError::Syntax)? as i16;
                let (pan_speed, tilt_speed) = (*v, *w);
                command(if *kind == 0x02 {
                    Command::AbsolutePosition {
                        pan_speed,
                        tilt_speed,
                        pan,
                        tilt,
                    }
                } else {
                    Command::RelativePosition {
                        pan_speed,
                        tilt_speed,
                        pan,
                        tilt,
                    }
                })
            }
            [0x01, 0x06, 0x04] => command(Command::Home),
            [0x01, 0x04, 0x07, 0x00] => command(Command::ZoomStop),
            [0x01, 0x04, 0x07, 0x02] => command(Command::ZoomTele(None)),
            [0x01, 0x04, 0x07, 0x03] => command(Command::ZoomWide(None)),
            [0x01, 0x04, 0x07, p] if p & 0xF8 == 0x20 => command(Command::ZoomTele(Some(p & 0x07))),
            [0x01, 0x04, 0x07, p] if p & 0xF8 == 0x30 => command(Command::ZoomWide(Some(p & 0x07))),
            [0x01, 0x04, 0x47, rest @ ..] if rest.len() == 4 => command(Command::ZoomDirect(
                from_nibbles(rest).ok_or(ParseError::Syntax)?,
            )),
            [0x01, 0x04, 0x3F, 0x00, p] => command(Command::PresetReset(*p)),
            [0x01, 0x04, 0x3F, 0x01, p] => command(Command::PresetSet(*p)),
            [0x01, 0x04, 0x3F, 0x02, p] => command(Command::PresetRecall(*p)),
            [0x01, 0x00, 0x01] => command(Command::InterfaceClear),
            [0x01, 0x7E, 0x01, 0x0A, 0x00, p @ (0x02 | 0x03)] => {
                command(Command::Tally(*p == 0x02))
            }
            [0x09, 0x06, 0x12] => Ok(Message::Inquiry(Inquiry::PanTiltPosition)),
            [0x09, 0x04, 0x47] => Ok(Message::Inquiry(Inquiry::ZoomPosition)),
            [0x09, 0x04, 0x00] => Ok(Message::Inquiry(Inquiry::Power)),
            [0x09, 0x04, 0x38] => Ok(Message::Inquiry(Inquiry::FocusMode)),
            _ => Err(ParseError::Syntax),
        }
    }
}

/// VISCA error codes (`z0 6y ee FF`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorCode {
    MessageLength,
    Syntax,
    CommandBufferFull,
    CommandCanceled,
    NoSocket,
    NotExecutable,
}

impl ErrorCode {
    pub const fn code(self) -> u8 {
        match self {
            ErrorCode::MessageLength => 0x01,
            ErrorCode::Syntax => 0x02,
            ErrorCode::CommandBufferFull => 0x03,
            ErrorCode::CommandCanceled => 0x04,
            ErrorCode::NoSocket => 0x05,
            ErrorCode::NotExecutable => 0x41,
        }
    }

    pub const fn from_code(code: u8) -> Option<Self> {
        match code {
            0x01 => Some(ErrorCode::MessageLength),
            0x02 => Some(ErrorCode::Syntax),
            0x03 => Some(ErrorCode::CommandBufferFull),
            0x04 => Some(ErrorCode::CommandCanceled),
            0x05 => Some(ErrorCode::NoSocket),
            0x41 => Some(ErrorCode::NotExecutable),
            _ => None,
        }
    }
}

/// A camera's reply to a command or an inquiry (from camera 1: `90 ...`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Reply {
    /// `90 4y FF`: the command was accepted into socket `y`.
    Ack { socket: u8 },
    /// `90 5y FF`, or `90 50 data.. FF` for an inquiry.
    Completion { socket: u8, data: Vec<u8> },
    /// `90 6y ee FF`.
    Error { socket: u8, code: ErrorCode },
}

impl Reply {
    pub fn encode(&self) -> Vec<u8> {
        let mut m = vec![0x90];
        match self {
            Reply::Ack { socket } => m.push(0x40 | (socket & 0x0F)),
            Reply::Completion { socket, data } => {
                m.push(0x50 | (socket & 0x0F));
                m.extend_from_slice(data);
            }
            Reply::Error { socket, code } => m.extend([0x60 | (socket & 0x0F), code.code()]),
        }
        m.push(0xFF);
        m
    }

    pub fn parse(m: &[u8]) -> Result<Self, ParseError> {
        if m.len() < 3 || m.len() > MAX_PAYLOAD {
            return Err(ParseError::BadLength(m.len()));
        }
        if m[m.len() - 1] != 0xFF {
            return Err(ParseError::NoTerminator);
        }
        if m[0] & 0xF0 != 0x90 {
            return Err(ParseError::Address(m[0]));
        }
        let socket = m[1] & 0x0F;
        match (m[1] & 0xF0, &m[2..m.len() - 1]) {
            (0x40, []) => Ok(Reply::Ack { socket }),
            (0x50, data) => Ok(Reply::Completion {
                socket,
                data: data.to_vec(),
            }),
            (0x60, [code]) => Ok(Reply::Error {
                socket,
                code: ErrorCode::from_code(*code).ok_or(ParseError::Syntax)?,
            }),
            _ => Err(ParseError::Syntax),
        }
    }
}

/// Control commands (payload type `0200`) and their replies (`0201`).
pub mod control {
    /// RESET: the receiver takes the next sequence number as it comes.
    pub const RESET: [u8; 1] = [0x01];
    /// The reply to RESET.
    pub const RESET_ACK: [u8; 1] = [0x01];
    /// Error reply: the sequence number was not the expected one.
    pub const ERROR_SEQUENCE: [u8; 2] = [0x0F, 0x01];
    /// Error reply: the message type was wrong.
    pub const ERROR_MESSAGE_TYPE: [u8; 2] = [0x0F, 0x02];
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hex(text: &str) -> Vec<u8> {
        text.split_whitespace()
            .map(|b| u8::from_str_radix(b, 16).unwrap())
            .collect()
    }

    /// Byte sequences written out from Sony's VISCA command tables (EVI-H100S / BRC-H900
    /// technical manuals), and the commands they mean.
    fn table() -> Vec<(&'static str, Message)> {
        use Command::*;
        let drive = |pan, tilt| {
            Message::Command(PanTiltDrive {
                pan_speed: 0x0C,
                tilt_speed: 0x0A,
                pan,
                tilt,
            })
        };
        vec![
            ("81 01 06 01 0C 0A 03 01 FF", drive(Pan::Stop, Tilt::Up)),
            ("81 01 06 01 0C 0A 03 02 FF", drive(Pan::Stop, Tilt::Down)),
            ("81 01 06 01 0C 0A 01 03 FF", drive(Pan::Left, Tilt::Stop)),
            ("81 01 06 01 0C 0A 02 03 FF", drive(Pan::Right, Tilt::Stop)),
            ("81 01 06 01 0C 0A 01 01 FF", drive(Pan::Left, Tilt::Up)),
            ("81 01 06 01 0C 0A 02 01 FF", drive(Pan::Right, Tilt::Up)),
            ("81 01 06 01 0C 0A 01 02 FF", drive(Pan::Left, Tilt::Down)),
            ("81 01 06 01 0C 0A 02 02 FF", drive(Pan::Right, Tilt::Down)),
            ("81 01 06 01 0C 0A 03 03 FF", drive(Pan::Stop, Tilt::Stop)),
            // A stopped axis with speed 0, as visca-over-ip sends its stop and single-axis
            // drives.
            (
                "81 01 06 01 05 00 02 03 FF",
                Message::Command(PanTiltDrive {
                    pan_speed: 5,
                    tilt_speed: 0,
                    pan: Pan::Right,
                    tilt: Tilt::Stop,
                }),
            ),
            (
                "81 01 06 02 18 17 0F 0C 0D 0E 00 01 02 03 FF",
                Message::Command(AbsolutePosition {
                    pan_speed: 0x18,
                    tilt_speed: 0x17,
                    pan: 0xFCDEu16 as i16,
                    tilt: 0x0123,
                }),
            ),
            (
                "81 01 06 03 01 01 00 00 01 00 0F 0F 0F 0F FF",
                Message::Command(RelativePosition {
                    pan_speed: 1,
                    tilt_speed: 1,
                    pan: 0x0010,
                    tilt: -1,
                }),
            ),
            ("81 01 06 04 FF", Message::Command(Home)),
            ("81 01 04 07 00 FF", Message::Command(ZoomStop)),
            ("81 01 04 07 02 FF", Message::Command(ZoomTele(None))),
            ("81 01 04 07 03 FF", Message::Command(ZoomWide(None))),
            ("81 01 04 07 25 FF", Message::Command(ZoomTele(Some(5)))),
            ("81 01 04 07 30 FF", Message::Command(ZoomWide(Some(0)))),
            (
                "81 01 04 47 04 00 00 00 FF",
                Message::Command(ZoomDirect(0x4000)),
            ),
            ("81 01 04 3F 00 05 FF", Message::Command(PresetReset(5))),
            ("81 01 04 3F 01 05 FF", Message::Command(PresetSet(5))),
            ("81 01 04 3F 02 0F FF", Message::Command(PresetRecall(15))),
            ("81 01 00 01 FF", Message::Command(InterfaceClear)),
            ("81 01 7E 01 0A 00 02 FF", Message::Command(Tally(true))),
            ("81 01 7E 01 0A 00 03 FF", Message::Command(Tally(false))),
            ("81 09 06 12 FF", Message::Inquiry(Inquiry::PanTiltPosition)),
            ("81 09 04 47 FF", Message::Inquiry(Inquiry::ZoomPosition)),
            ("81 09 04 00 FF", Message::Inquiry(Inquiry::Power)),
            ("81 09 04 38 FF", Message::Inquiry(Inquiry::FocusMode)),
        ]
    }

    #[test]
    fn every_message_of_the_tables_round_trips() {
        for (bytes, message) in table() {
            assert_eq!(message.encode(), hex(bytes), "{message:?}");
            assert_eq!(Message::parse(&hex(bytes)), Ok(message), "{bytes}");
        }
        // The broadcast interface clear.
        assert_eq!(
            Message::parse(&hex("88 01 00 01 FF")),
            Ok(Message::Command(Command::InterfaceClear))
        );
    }

    #[test]
    fn replies_round_trip() {
        for (bytes, reply) in [
            ("90 41 FF", Reply::Ack { socket: 1 }),
            (
                "90 52 FF",
                Reply::Completion {
                    socket: 2,
                    data: vec![],
                },
            ),
            (
                "90 50 02 FF",
                Reply::Completion {
                    socket: 0,
                    data: vec![0x02],
                },
            ),
            (
                "90 61 02 FF",
                Reply::Error {
                    socket: 1,
                    code: ErrorCode::Syntax,
                },
            ),
            (
                "90 60 01 FF",
                Reply::Error {
                    socket: 0,
                    code: ErrorCode::MessageLength,
                },
            ),
            (
                "90 61 41 FF",
                Reply::Error {
                    socket: 1,
                    code: ErrorCode::NotExecutable,
                },
            ),
        ] {
            assert_eq!(reply.encode(), hex(bytes), "{reply:?}");
            assert_eq!(Reply::parse(&hex(bytes)), Ok(reply), "{bytes}");
        }
    }

    #[test]
    fn a_datagram_header_is_read_as_published() {
        // visca-over-ip's RESET at start-up: control, 1 byte, sequence 1, payload 01.
        let reset = hex("02 00 00 01 00 00 00 01 01");
        let d = Datagram::parse(&reset).unwrap();
        assert_eq!(d.payload_type, PayloadType::Control);
        assert_eq!(d.sequence, 1);
        assert_eq!(d.payload, control::RESET);
        let home = Message::Command(Command::Home).encode();
        let bytes = Datagram::encode(PayloadType::Command, 0x0102_0304, &home);
        assert_eq!(bytes, hex("01 00 00 05 01 02 03 04 81 01 06 04 FF"));
        assert_eq!(Datagram::parse(&bytes).unwrap().payload, &home[..]);
    }

    #[test]
    fn malformed_datagrams_are_told_apart() {
        assert_eq!(Datagram::parse(&hex("01 00 00")), Err(ParseError::Short(3)));
        assert_eq!(
            Datagram::parse(&hex("07 00 00 01 00 00 00 01 01")),
            Err(ParseError::UnknownType(0x0700))
        );
        assert_eq!(
            Datagram::parse(&hex("01 00 00 06 00 00 00 01 81 01 06 04 FF")),
            Err(ParseError::LengthMismatch {
                declared: 6,
                actual: 5
            })
        );
        assert_eq!(
            Datagram::parse(&hex("01 00 00 00 00 00 00 01")),
            Err(ParseError::BadLength(0))
        );
        assert_eq!(
            Message::parse(&hex("81 01 06 04 FE")),
            Err(ParseError::NoTerminator)
        );
        assert_eq!(
            Message::parse(&hex("82 01 06 04 FF")),
            Err(ParseError::Address(0x82))
        );
        // A speed out of the table, a direction code that does not exist, a nibble byte
        // with its high bits set.
        for bad in [
            "81 01 06 01 19 0A 03 03 FF",
            "81 01 06 01 00 0A 01 03 FF",
            "81 01 06 01 0C 0A 04 03 FF",
            "81 01 04 47 10 00 00 00 FF",
            "81 01 04 07 40 FF",
            "81 09 04 99 FF",
        ] {
            assert_eq!(Message::parse(&hex(bad)), Err(ParseError::Syntax), "{bad}");
        }
        assert_eq!(
            ParseError::LengthMismatch {
                declared: 1,
                actual: 2
            }
            .error_code()
            .code(),
            0x01
        );
        assert_eq!(ParseError::Syntax.error_code().code(), 0x02);
    }

    /// A million random and mutated datagrams: the parsers answer each with a value or an
    /// error, and whatever parses encodes back to the same bytes.
    #[test]
    fn a_million_random_and_mutated_datagrams_never_break_the_parser() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(8);
        let valid: Vec<Vec<u8>> = table().iter().map(|(b, _)| hex(b)).collect();
        let mut parsed = 0u32;
        for i in 0..1_000_000u32 {
            let bytes: Vec<u8> = if i % 2 == 0 {
                let len = rng.gen_range(0..40);
                (0..len).map(|_| rng.r#gen()).collect()
            } else {
                // A valid message in a valid header, then one to three bytes changed, cut or
                // added.
                let m = &valid[rng.gen_range(0..valid.len())];
                let mut d = Datagram::encode(PayloadType::Command, rng.r#gen(), m);
                for _ in 0..rng.gen_range(1..=3) {
                    match rng.gen_range(0..3) {
                        0 if !d.is_empty() => {
                            let at = rng.gen_range(0..d.len());
                            d[at] = rng.r#gen();
                        }
                        1 if d.len() > 1 => {
                            d.truncate(rng.gen_range(0..d.len()));
                        }
                        _ => d.push(rng.r#gen()),
                    }
                }
                d
            };
            if let Ok(d) = Datagram::parse(&bytes) {
                assert_eq!(
                    Datagram::encode(d.payload_type, d.sequence, d.payload),
                    bytes
                );
                if let Ok(m) = Message::parse(d.payload) {
                    parsed += 1;
                    // The broadcast interface clear re-encodes as camera 1's.
                    if d.payload[0] == 0x81 {
                        assert_eq!(m.encode(), d.payload, "{bytes:02x?}");
                    }
                }
                let _ = Reply::parse(d.payload);
            }
        }
        // Mutations leave some messages intact (a changed sequence byte): the mutated half
        // does reach the message parser.
        assert!(parsed > 10_000, "{parsed}");
    }
}
