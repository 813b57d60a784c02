//! [`FoxgloveWriter`]: the one MCAP writer of Foxglove JSON messages, shared by the scene shards
//! of `momad data pack` ([`crate::shards`]) and the prediction export of `momad eval --mcap`.
//!
//! Files are zstd-compressed in 1 MiB chunks with single-threaded compression, so the same
//! messages give byte-identical files; every message gets the next sequence number of the file
//! and is logged (and published) at its `log_us` time.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;

use mcap::records::{MessageHeader, Metadata};
use mcap::{Compression, McapResult, WriteOptions};

use crate::foxglove;

/// An MCAP file being written, with JSON channels of Foxglove schemas.
pub struct FoxgloveWriter {
    w: mcap::Writer<BufWriter<File>>,
    seq: u32,
}

impl std::fmt::Debug for FoxgloveWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FoxgloveWriter")
            .field("messages", &self.seq)
            .finish_non_exhaustive()
    }
}

impl FoxgloveWriter {
    /// Starts an MCAP file in `file` (library tag `momad/<version>`, no profile).
    ///
    /// # Errors
    /// The MCAP header could not be written.
    pub fn new(file: File) -> McapResult<Self> {
        let w = WriteOptions::new()
            .compression(Some(Compression::Zstd))
            .compression_threads(0)
            .chunk_size(Some(1 << 20))
            .profile("")
            .library(concat!("momad/", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))?;
        Ok(Self { w, seq: 0 })
    }

    /// Adds a JSON channel on `topic` with the JSON Schema of `schema`
    /// ([`foxglove::schema`]); returns its id for [`write`](Self::write).
    ///
    /// # Errors
    /// The schema or channel record could not be written.
    pub fn channel(&mut self, schema: &str, topic: &str) -> McapResult<u16> {
        let sid = self
            .w
            .add_schema(schema, "jsonschema", &foxglove::schema(schema))?;
        self.w.add_channel(sid, topic, "json", &BTreeMap::new())
    }

    /// Writes one message (`data`, JSON) on `channel`, logged at `log_us` µs (negative times
    /// clamp to 0).
    ///
    /// # Errors
    /// The message could not be written.
    pub fn write(&mut self, channel: u16, log_us: i64, data: &[u8]) -> McapResult<()> {
        let t = log_us.max(0) as u64 * 1000;
        self.w.write_to_known_channel(
            &MessageHeader {
                channel_id: channel,
                sequence: self.seq,
                log_time: t,
                publish_time: t,
            },
            data,
        )?;
        self.seq += 1;
        Ok(())
    }

    /// Messages written so far.
    pub fn messages(&self) -> usize {
        self.seq as usize
    }

    /// Writes a metadata record.
    ///
    /// # Errors
    /// The record could not be written.
    pub fn metadata(&mut self, name: &str, entries: BTreeMap<String, String>) -> McapResult<()> {
        self.w.write_metadata(&Metadata {
            name: name.into(),
            metadata: entries,
        })
    }

    /// Writes the summary and footer and flushes the file.
    ///
    /// # Errors
    /// The end of the file could not be written.
    pub fn finish(mut self) -> McapResult<()> {
        self.w.finish().map(drop)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_are_numbered_in_order_and_read_back() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.mcap");
        let mut w = FoxgloveWriter::new(File::create(&path).unwrap()).unwrap();
        let a = w.channel("foxglove.PoseInFrame", "/a").unwrap();
        let b = w.channel("foxglove.FrameTransform", "/b").unwrap();
        w.write(a, 5, b"{\"x\":1}").unwrap();
        w.write(b, -3, b"{\"y\":2}").unwrap();
        w.write(a, 7, b"{\"x\":3}").unwrap();
        assert_eq!(w.messages(), 3);
        w.metadata("info", BTreeMap::from([("k".into(), "v".into())]))
            .unwrap();
        w.finish().unwrap();

        let bytes = std::fs::read(&path).unwrap();
        let got: Vec<(String, u32, u64, Vec<u8>)> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| {
                let m = m.unwrap();
                (
                    m.channel.topic.clone(),
                    m.sequence,
                    m.log_time,
                    m.data.into_owned(),
                )
            })
            .collect();
        assert_eq!(
            got,
            vec![
                ("/a".into(), 0, 5000, b"{\"x\":1}".to_vec()),
                ("/b".into(), 1, 0, b"{\"y\":2}".to_vec()),
                ("/a".into(), 2, 7000, b"{\"x\":3}".to_vec()),
            ]
        );
        let schema = mcap::MessageStream::new(&bytes)
            .unwrap()
            .next()
            .unwrap()
            .unwrap()
            .channel
            .schema
            .clone()
            .unwrap();
        assert_eq!(schema.name, "foxglove.PoseInFrame");
        assert_eq!(schema.encoding, "jsonschema");
    }
}
