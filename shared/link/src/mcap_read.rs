//! MCAP files read back within bounds: every message up to the end or the
//! first damaged record, with no record allowed to claim more memory than
//! the file could hold ([`read_lenient`]). The recorders write with the
//! `mcap` crate directly; every reader of a recording goes through here.

/// The longest record, bytes, [`read_lenient`] accepts in a file of
/// `file_len` bytes: 16 × the file (a compressed chunk may hold a record
/// larger than the file), at least 64 MiB. mavins writes records of a few
/// kB.
pub fn record_length_limit(file_len: usize) -> usize {
    file_len.saturating_mul(16).max(64 << 20)
}

/// A recording read back leniently.
#[derive(Debug)]
pub struct LenientRead {
    /// Messages read, in file order.
    pub messages: Vec<mcap::Message<'static>>,
    /// The read ended at an error (a truncated or damaged file) rather than
    /// at the data end; its text.
    pub stopped_at: Option<String>,
}

/// Reads every message of an MCAP file up to the end or the first damaged
/// record: a file cut by `kill -9` (no summary, no footer, no end magic)
/// yields everything up to the last completed chunk, i.e. the last flush.
///
/// No record may claim more than [`record_length_limit`] bytes: the mcap
/// crate's own streams set no limit inside a chunk, so a length field that
/// lies by a terabyte would be handed to the allocator (which aborts).
pub fn read_lenient(bytes: &[u8]) -> LenientRead {
    use mcap::sans_io::{LinearReaderOptions, MessageReadEvent, MessageReader};
    let mut reader = MessageReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_end_magic(true)
            .with_record_length_limit(record_length_limit(bytes.len())),
    );
    let mut rest = bytes;
    let mut messages = Vec::new();
    let mut stopped_at = None;
    // The mcap crate (0.26) indexes some damaged records without a length
    // check (an attachment cut before its CRC) and panics: such a file is
    // read up to that record, as any other damage is, and the panic's
    // message is not printed (the hook is silent while reading; the
    // callers are command-line tools reading one file, so nothing else
    // panics meanwhile).
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    loop {
        let next = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| reader.next_event()));
        match next {
            Ok(None) => {
                // The reader also ends quietly at the end of the bytes when
                // they end between two records (a file cut just after a
                // flush): only a file with its footer and end magic is
                // whole.
                if mcap::read::footer(bytes).is_err() {
                    stopped_at = Some(
                        "the file ends before its summary and footer (not finished: \
                         cut by a kill, a crash or a full disk?)"
                            .into(),
                    );
                }
                break;
            }
            Ok(Some(Ok(MessageReadEvent::ReadRequest(need)))) => {
                let n = need.min(rest.len());
                reader.insert(n).copy_from_slice(&rest[..n]);
                reader.notify_read(n);
                rest = &rest[n..];
            }
            Ok(Some(Ok(MessageReadEvent::Message(m)))) => messages.push(m),
            Ok(Some(Err(e))) => {
                stopped_at = Some(e.to_string());
                break;
            }
            Err(_) => {
                stopped_at = Some("a damaged record the MCAP reader cannot parse".into());
                break;
            }
        }
    }
    std::panic::set_hook(hook);
    LenientRead {
        messages,
        stopped_at,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    /// An LZ4-chunked file of `n` messages on one channel, chunks of about
    /// 4 kB, written by the mcap crate.
    fn recording(n: u32) -> Vec<u8> {
        let mut out = std::io::Cursor::new(Vec::new());
        {
            let mut w = mcap::WriteOptions::new()
                .compression(Some(mcap::Compression::Lz4))
                .chunk_size(Some(4096))
                .create(&mut out)
                .expect("writer");
            let schema = w.add_schema("s", "jsonschema", b"{}").expect("schema");
            let ch = w
                .add_channel(schema, "/t", "json", &BTreeMap::new())
                .expect("channel");
            for k in 0..n {
                let header = mcap::records::MessageHeader {
                    channel_id: ch,
                    sequence: k,
                    log_time: u64::from(k) * 1000,
                    publish_time: u64::from(k) * 1000,
                };
                let body = format!("{{\"k\":{k},\"pad\":\"{}\"}}", "x".repeat(k as usize % 97));
                w.write_to_known_channel(&header, body.as_bytes())
                    .expect("message");
            }
            w.finish().expect("finish");
        }
        out.into_inner()
    }

    /// GIVEN a finished file WHEN read leniently THEN the messages are the
    /// strict reader's (the crate's `MessageStream`), and nothing stopped.
    #[test]
    fn a_finished_file_reads_as_the_strict_reader_reads_it() {
        let bytes = recording(2000);
        let strict: Vec<_> = mcap::MessageStream::new(&bytes)
            .expect("stream")
            .collect::<Result<_, _>>()
            .expect("strict read");
        let read = read_lenient(&bytes);
        assert_eq!(read.stopped_at, None);
        assert_eq!(read.messages.len(), 2000);
        assert_eq!(read.messages, strict);
    }

    /// GIVEN the same file cut at many points WHEN read leniently THEN each
    /// read is a prefix of the whole (in order, unaltered), ends with a
    /// reason, and a later cut never reads fewer messages.
    #[test]
    fn a_cut_file_reads_a_prefix_and_says_where_it_stopped() {
        let bytes = recording(400);
        let whole = read_lenient(&bytes).messages;
        let mut last = 0;
        // Every byte: cuts at record and chunk boundaries included.
        for cut in 0..bytes.len() - 1 {
            let read = read_lenient(&bytes[..cut]);
            assert!(read.stopped_at.is_some(), "cut at {cut}: no reason");
            let n = read.messages.len();
            assert!(n >= last, "cut at {cut}: {n} < {last}");
            assert_eq!(read.messages[..], whole[..n], "cut at {cut}");
            last = n;
        }
        assert!(last > 300, "the last cut read {last} of 400");
    }

    #[test]
    fn the_record_limit_grows_with_the_file_from_64_mib() {
        assert_eq!(record_length_limit(0), 64 << 20);
        assert_eq!(record_length_limit(1 << 30), 16 << 30);
        assert_eq!(record_length_limit(usize::MAX), usize::MAX);
    }
}
