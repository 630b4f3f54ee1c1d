//! Framing: commands (short and long form), messages (int32 length + commands) and status
//! responses. Only bytes here; no sockets.

use super::codec::Reader;
use super::error::DecodeError;

/// Appends one command with `id` and `content`, in the short form (ubyte length) when it fits
/// and the long form (0x00 + int32 length counting the 6 header bytes) otherwise.
pub fn put_command(out: &mut Vec<u8>, id: u8, content: &[u8]) {
    let short_len = content.len() + 2;
    if short_len <= 255 {
        out.push(short_len as u8);
    } else {
        out.push(0);
        out.extend_from_slice(&((content.len() + 6) as i32).to_be_bytes());
    }
    out.push(id);
    out.extend_from_slice(content);
}

/// Wraps encoded commands into a message: int32 total length (counting itself) + commands.
pub fn frame_into(out: &mut Vec<u8>, commands: &[u8]) {
    out.clear();
    out.extend_from_slice(&((commands.len() + 4) as i32).to_be_bytes());
    out.extend_from_slice(commands);
}

/// Reads one command: its id and a reader over exactly its content.
pub fn read_command<'a>(r: &mut Reader<'a>) -> Result<(u8, Reader<'a>), DecodeError> {
    let at = r.offset();
    let short = r.u8()?;
    let (content_len, header) = if short > 0 {
        if short < 2 {
            return Err(DecodeError { offset: at, what: format!("command length {short} is shorter than its header") });
        }
        (short as usize - 2, 2)
    } else {
        let long = r.i32()?;
        if long < 6 {
            return Err(DecodeError { offset: at, what: format!("long command length {long} is shorter than its header") });
        }
        (long as usize - 6, 6)
    };
    let id = r.u8()?;
    if content_len > r.remaining() {
        return Err(DecodeError {
            offset: at,
            what: format!("command 0x{id:02x} of {} bytes exceeds the {} bytes left", content_len + header, r.remaining() + header),
        });
    }
    let content = r.sub(content_len, "command content")?;
    Ok((id, content))
}

/// A status response: which command it answers, its result code and SUMO's description.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Status {
    pub command: u8,
    /// 0x00 OK, 0x01 not implemented, 0xFF error.
    pub result: u8,
    pub description: String,
}

/// Reads one status response.
pub fn read_status(r: &mut Reader<'_>) -> Result<Status, DecodeError> {
    let (command, mut content) = read_command(r)?;
    let result = content.u8()?;
    let description = content.string()?;
    content.finish("status response")?;
    Ok(Status { command, result, description })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::traci::codec::Writer;

    #[test]
    fn short_form_command() {
        let mut out = Vec::new();
        put_command(&mut out, 0x02, &[1, 2, 3]);
        assert_eq!(out, vec![5, 0x02, 1, 2, 3]);
        let mut r = Reader::new(&out);
        let (id, c) = read_command(&mut r).unwrap();
        assert_eq!((id, c.remaining()), (0x02, 3));
        r.finish("x").unwrap();
    }

    #[test]
    fn long_form_command() {
        let content = vec![7u8; 300];
        let mut out = Vec::new();
        put_command(&mut out, 0xC4, &content);
        assert_eq!(&out[..6], &[0, 0, 0, 0x01, 0x32, 0xC4]); // 306 = 0x132
        let mut r = Reader::new(&out);
        let (id, c) = read_command(&mut r).unwrap();
        assert_eq!((id, c.remaining()), (0xC4, 300));
    }

    #[test]
    fn boundary_between_forms() {
        for n in [252usize, 253, 254, 255] {
            let mut out = Vec::new();
            put_command(&mut out, 1, &vec![0; n]);
            let mut r = Reader::new(&out);
            let (_, c) = read_command(&mut r).unwrap();
            assert_eq!(c.remaining(), n);
            assert!(r.is_empty());
        }
    }

    #[test]
    fn status_parses_and_rejects_trailing_bytes() {
        let mut w = Writer::new();
        w.u8(0xFF).string("Vehicle 'x' is not known");
        let mut out = Vec::new();
        put_command(&mut out, 0xA4, w.as_bytes());
        let st = read_status(&mut Reader::new(&out)).unwrap();
        assert_eq!(st.command, 0xA4);
        assert_eq!(st.result, 0xFF);
        assert_eq!(st.description, "Vehicle 'x' is not known");

        let mut w = Writer::new();
        w.u8(0).string("").u8(9);
        let mut out = Vec::new();
        put_command(&mut out, 0x02, w.as_bytes());
        let err = read_status(&mut Reader::new(&out)).unwrap_err();
        assert!(err.what.contains("trailing"), "{err}");
    }

    #[test]
    fn truncated_command_names_its_offset() {
        let bytes = [10u8, 0x02, 0];
        let err = read_command(&mut Reader::with_base(&bytes, 4)).unwrap_err();
        assert_eq!(err.offset, 4);
        let bytes = [1u8, 0x02];
        assert!(read_command(&mut Reader::new(&bytes)).unwrap_err().what.contains("shorter"));
    }
}
