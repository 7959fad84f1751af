//! MCAP reading against the official conformance suite (416 files, each
//! beside the records a conforming reader must produce), and damaged variants
//! of those files: every byte of every chunk flipped in turn, every record
//! cut short. Nothing damaged may read as complete.

use crate::common::{assert_fails, data, mcap_records as records, run};
use freightsense::io::mcap::{Crcs, Recording, Window, recording_info};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Every conformance input, with its expected records.
fn suite() -> Vec<(PathBuf, Value)> {
    let root = data("mcap/conformance");
    let mut out = Vec::new();
    for group in std::fs::read_dir(&root).unwrap() {
        let group = group.unwrap().path();
        if !group.is_dir() {
            continue;
        }
        for f in std::fs::read_dir(&group).unwrap() {
            let p = f.unwrap().path();
            if p.extension().is_some_and(|e| e == "mcap") {
                let want: Value =
                    serde_json::from_str(&std::fs::read_to_string(p.with_extension("json")).unwrap()).unwrap();
                out.push((p, want));
            }
        }
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

fn field<'v>(record: &'v Value, name: &str) -> &'v Value {
    record["fields"].as_array().unwrap().iter().find(|f| f[0] == name).map(|f| &f[1]).unwrap()
}

fn num(record: &Value, name: &str) -> u64 {
    field(record, name).as_str().unwrap().parse().unwrap()
}

fn text(record: &Value, name: &str) -> String {
    field(record, name).as_str().unwrap().to_string()
}

/// What a conforming reader reads: (profile, library), per channel id
/// (topic, schema, schema encoding, message encoding, count, time range),
/// and each channel's messages in file order.
type Expected = ((String, String), BTreeMap<u16, (String, String, String, String, u64, Option<(u64, u64)>)>);

/// Each channel's messages: (log time, bytes).
type Messages = BTreeMap<u16, Vec<(u64, Vec<u8>)>>;

fn expected(want: &Value) -> (Expected, Messages) {
    let records = want["records"].as_array().unwrap();
    let mut header = (String::new(), String::new());
    let mut schemas = BTreeMap::new();
    let mut channels = BTreeMap::new();
    let mut messages = Messages::new();
    for r in records {
        match r["type"].as_str().unwrap() {
            "Header" => header = (text(r, "profile"), text(r, "library")),
            "Schema" => {
                schemas.insert(num(r, "id"), (text(r, "name"), text(r, "encoding")));
            }
            "Channel" => {
                let (schema, enc) = schemas.get(&num(r, "schema_id")).cloned().unwrap_or_default();
                channels.entry(num(r, "id") as u16).or_insert((
                    text(r, "topic"),
                    schema,
                    enc,
                    text(r, "message_encoding"),
                    0u64,
                    None::<(u64, u64)>,
                ));
            }
            "Message" => {
                let id = num(r, "channel_id") as u16;
                let t = num(r, "log_time");
                let c = channels.get_mut(&id).unwrap();
                c.4 += 1;
                c.5 = Some(c.5.map_or((t, t), |(a, b): (u64, u64)| (a.min(t), b.max(t))));
                let bytes = field(r, "data").as_array().unwrap().iter().map(|b| b.as_str().unwrap().parse().unwrap());
                messages.entry(id).or_default().push((t, bytes.collect()));
            }
            _ => {}
        }
    }
    ((header, channels), messages)
}

#[test]
fn every_conformance_file_reads_as_the_suite_says() {
    let suite = suite();
    assert_eq!(suite.len(), 416);
    let mut indexed = 0;
    for (path, want) in &suite {
        let ((header, channels), messages) = expected(want);
        let info = recording_info(path, Crcs::Verify).unwrap();
        assert!(info.damage.is_empty(), "{}: {:?}", path.display(), info.damage);
        assert_eq!((info.profile.clone(), info.library.clone()), header, "{}", path.display());
        let got: BTreeMap<u16, _> = info
            .channels
            .iter()
            .map(|c| {
                let row = (c.topic.clone(), c.schema.clone(), c.schema_encoding.clone(), c.message_encoding.clone());
                (c.id, (row.0, row.1, row.2, row.3, c.message_count, c.time_range_ns))
            })
            .collect();
        assert_eq!(got, channels, "{}", path.display());
        assert_eq!(info.message_count, channels.values().map(|c| c.4).sum::<u64>());
        // The batch reader: through the chunk index in log-time order (file
        // order among equal times) where there is one, else in file order.
        let rec = Recording::open(path).unwrap();
        indexed += rec.is_indexed() as usize;
        for (id, want) in &messages {
            let mut want = want.clone();
            if rec.is_indexed() {
                want.sort_by_key(|(t, _)| *t);
            }
            let channel = rec.channels().iter().find(|c| c.id == *id).unwrap();
            let got: Vec<(u64, Vec<u8>)> = rec
                .messages(channel, &Window::default())
                .unwrap()
                .map(|m| {
                    let m = m.unwrap();
                    (m.log_time_ns, m.data.unwrap())
                })
                .collect();
            assert_eq!(got, want, "{}", path.display());
        }
    }
    // The files with chunk indexes in a summary the crate reads (no repeated channel without its schema).
    println!("{} files read as the suite says, {indexed} of them through their chunk index", suite.len());
    assert!(indexed >= 60, "{indexed} files read through their index");
}

fn damage_of(path: &Path, bytes: &[u8]) -> usize {
    std::fs::write(path, bytes).unwrap();
    recording_info(path, Crcs::Verify).map_or(1, |i| i.damage.len())
}

#[test]
#[ignore = "slow sweep: cargo test --locked -- --ignored"]
fn every_byte_flipped_in_a_chunk_and_every_cut_record_reads_as_damaged() {
    let dir = tempfile::tempdir().unwrap();
    let (mut flips, mut cuts, mut chunked) = (0usize, 0usize, 0usize);
    for (path, _) in suite() {
        let bytes = std::fs::read(&path).unwrap();
        let tmp = dir.path().join("v.mcap");
        let recs = records(&bytes);
        for &(op, at, len) in &recs {
            if op == 0x06 {
                chunked += 1;
                for k in at..at + len {
                    let mut b = bytes.clone();
                    b[k] ^= 0xFF;
                    assert!(
                        damage_of(&tmp, &b) > 0,
                        "{}: byte {k} of the chunk at {at} flipped reads as complete",
                        path.display()
                    );
                    flips += 1;
                }
            }
            // Cut at the record's start, inside its length, and half-way through it.
            for cut in [at, at + 4, at + len / 2] {
                assert!(damage_of(&tmp, &bytes[..cut]) > 0, "{}: cut at {cut} reads as complete", path.display());
                cuts += 1;
            }
        }
        // Cut inside the closing magic.
        assert!(damage_of(&tmp, &bytes[..bytes.len() - 3]) > 0, "{}", path.display());
    }
    println!("{chunked} chunks, {flips} one-byte flips, {cuts} cuts: every one damaged");
    assert!(chunked >= 300 && flips > 50_000 && cuts > 5_000, "{chunked} chunks, {flips} flips, {cuts} cuts");
}

/// A chunked conformance file with the CRC of its first chunk's records
/// made wrong, and that chunk's offset.
fn bad_chunk_crc() -> (Vec<u8>, usize) {
    let path = data("mcap/conformance/TenMessages/TenMessages-ch-chx-mx-st-sum.mcap");
    let mut bytes = std::fs::read(path).unwrap();
    let (_, at, _) = records(&bytes).into_iter().find(|r| r.0 == 0x06).unwrap();
    // Chunk body: start time, end time, uncompressed size (8 bytes each), then the CRC.
    bytes[at + 9 + 24] ^= 0x01;
    (bytes, at)
}

#[test]
fn topics_names_the_damaged_chunk_and_no_verify_reads_it_anyway() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("crc.mcap");
    let (bytes, at) = bad_chunk_crc();
    std::fs::write(&p, bytes).unwrap();
    let r = run(&["topics", p.to_str().unwrap()], None);
    assert_fails(&r, 2, &["crc.mcap", &format!("damaged at byte {at}: a damaged chunk"), "its CRC fails"]);
    let o = r.json();
    assert_eq!(o["complete"], false);
    assert_eq!(o["damage"][0]["offset_bytes"], at);
    // The chunk's CRC field lies in the data section, whose own CRC fails too.
    assert!(o["damage"][1]["message"].as_str().unwrap().contains("CRC"), "{}", o["damage"]);
    assert_eq!(o["message_count"], 0, "the chunk's messages are not counted");
    let r = run(&["topics", "--no-verify", p.to_str().unwrap()], None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert_eq!((r.json()["complete"].as_bool(), r.json()["message_count"].as_u64()), (Some(true), Some(10)));
}

#[test]
fn a_message_on_an_undeclared_channel_is_refused_by_id() {
    // An unchunked file: header, schema, channel 1, a message on channel 1, then one on channel 7.
    let mut w =
        mcap::Writer::with_options(std::io::Cursor::new(Vec::new()), mcap::WriteOptions::new().use_chunks(false))
            .unwrap();
    let schema = w.add_schema("Example", "c", b"456").unwrap();
    let ch = w.add_channel(schema, "example", "a", &BTreeMap::new()).unwrap();
    let header = mcap::records::MessageHeader { channel_id: ch, sequence: 0, log_time: 2, publish_time: 1 };
    w.write_to_known_channel(&header, &[1, 2, 3]).unwrap();
    w.finish().unwrap();
    let mut bytes = w.into_inner().into_inner();
    let (_, at, len) = records(&bytes).into_iter().find(|r| r.0 == 0x05).unwrap();
    let mut stray = bytes[at..at + len].to_vec();
    stray[9] = 7;
    bytes.splice(at + len..at + len, stray);
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("stray.mcap");
    std::fs::write(&p, &bytes).unwrap();
    let r = run(&["topics", "--no-verify", p.to_str().unwrap()], None);
    assert_fails(&r, 2, &["stray.mcap", "channel id 7", "which no channel record declares"]);
    assert_eq!(r.json()["message_count"], 1, "the message before it is counted, the stray one is not");
    // A batch reading the file stops there too, naming the id.
    let rec = Recording::open_with(&p, Crcs::Skip).unwrap();
    let channel = rec.channels()[0].clone();
    let got: Vec<_> = rec.messages(&channel, &Window::default()).unwrap().collect();
    assert_eq!(got.len(), 2);
    assert_eq!(got[0].as_ref().unwrap().data.as_deref().unwrap(), &[1, 2, 3]);
    let e = got[1].as_ref().unwrap_err().to_string();
    assert!(e.contains("channel id 7, which no channel record declares"), "{e}");
}

#[test]
fn a_summary_that_fails_its_crc_is_not_trusted() {
    let path = data("mcap/conformance/TenMessages/TenMessages-ch-chx-mx-st-sum.mcap");
    let mut bytes = std::fs::read(path).unwrap();
    // The last byte of the summary section (just before the footer's opcode).
    let footer_at = bytes.len() - 8 - 29;
    bytes[footer_at - 1] ^= 0x40;
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("summary.mcap");
    std::fs::write(&p, &bytes).unwrap();
    let rec = Recording::open(&p).unwrap();
    let d = rec.summary_damage().expect("the summary's CRC is checked").to_string();
    assert!(d.contains("summary section fails its CRC"), "{d}");
    // Its messages are still read, through the file.
    let channel = rec.channels()[0].clone();
    assert_eq!(rec.messages(&channel, &Window::default()).unwrap().count(), 10);
    assert!(Recording::open_with(&p, Crcs::Skip).unwrap().summary_damage().is_none());
}
