//! Test support shared by the `formats_*` tests: a tiny C3D writer (every processor type, float
//! and integer data, labels split over LABELS/LABELS2, analog values, a zero-length parameter,
//! further POINT lists such as ANGLES) so the C3D reader can be tested on files whose every
//! byte the test controls; and a small ROS 2 bag writer (one topic of each supported type and
//! one other).

#![allow(dead_code)]

use std::collections::BTreeMap;
use std::io::Cursor;

use dhcal_core::formats::c3d::Processor;
use dhcal_core::formats::ros2::{encode_cdr, msg, JOINT_STATE, POSE_STAMPED, TF_MESSAGE, TRANSFORM_STAMPED};

/// One point sample to write: coordinates in file units and the residual word (negative =
/// invalid).
#[derive(Clone, Copy)]
pub struct Sample {
    pub xyz: [f32; 3],
    pub word: i16,
}

/// What to write.
pub struct C3dSpec {
    pub processor: Processor,
    /// Negative: float data; positive: integer data (file units per count).
    pub scale: f32,
    pub rate_hz: f32,
    pub first_frame: u16,
    pub labels: Vec<String>,
    /// Labels beyond this many go to LABELS2.
    pub labels_split: usize,
    pub units: String,
    /// Analog values after the points of each frame.
    pub analog_per_frame: u16,
    pub frames: Vec<Vec<Sample>>,
    /// More than 65535 frames: say so in TRIAL:ACTUAL_*_FIELD (Vicon) or POINT:LONG_FRAMES.
    pub long: LongFrames,
    /// Further POINT string lists, e.g. `("ANGLES", ["LHipAngles"])` (model outputs).
    pub point_lists: Vec<(&'static str, Vec<String>)>,
}

/// How a file of more than 65535 frames says its length.
#[derive(Clone, Copy, PartialEq)]
pub enum LongFrames {
    Trial,
    LongFramesFloat,
}

fn u16b(p: Processor, v: u16) -> [u8; 2] {
    match p {
        Processor::Mips => v.to_be_bytes(),
        _ => v.to_le_bytes(),
    }
}

fn f32b(p: Processor, v: f32) -> [u8; 4] {
    match p {
        Processor::Intel => v.to_le_bytes(),
        Processor::Mips => v.to_be_bytes(),
        Processor::Dec => {
            if v == 0.0 {
                [0; 4]
            } else {
                (v * 4.0).to_bits().rotate_left(16).to_le_bytes()
            }
        }
    }
}

/// One parameter record (without the next-record offset, which the section writer fills in).
struct Rec {
    group_id: i8,
    name: &'static str,
    /// None: a group record.
    body: Option<(i8, Vec<u8>, Vec<u8>)>,
}

fn chars(dims: &[u8], strings: &[String]) -> (i8, Vec<u8>, Vec<u8>) {
    let len = dims[0] as usize;
    let mut data = Vec::new();
    for s in strings {
        let mut b = s.as_bytes().to_vec();
        b.resize(len, b' ');
        data.extend(b);
    }
    (-1, dims.to_vec(), data)
}

pub fn write_c3d(spec: &C3dSpec) -> Vec<u8> {
    let p = spec.processor;
    let n = spec.labels.len();
    let float = spec.scale < 0.0;
    let int = |v: u16| (2i8, Vec::new(), u16b(p, v).to_vec());
    let flt = |v: f32| (4i8, Vec::new(), f32b(p, v).to_vec());
    let (l1, l2) = spec.labels.split_at(spec.labels_split.min(n));
    let mut recs = vec![
        Rec {
            group_id: -1,
            name: "POINT",
            body: None,
        },
        Rec {
            group_id: 1,
            name: "USED",
            body: Some(int(n as u16)),
        },
        Rec {
            group_id: 1,
            name: "SCALE",
            body: Some(flt(spec.scale)),
        },
        Rec {
            group_id: 1,
            name: "RATE",
            body: Some(flt(spec.rate_hz)),
        },
        Rec {
            group_id: 1,
            name: "FRAMES",
            body: Some(int(spec.frames.len() as u16)),
        },
        Rec {
            group_id: 1,
            name: "DATA_START",
            body: Some(int(4)),
        },
        Rec {
            group_id: 1,
            name: "UNITS",
            body: Some(chars(
                &[spec.units.len() as u8],
                std::slice::from_ref(&spec.units),
            )),
        },
        Rec {
            group_id: 1,
            name: "LABELS",
            body: Some(chars(&[8, l1.len() as u8], l1)),
        },
        Rec {
            group_id: -2,
            name: "ANALOG",
            body: None,
        },
        Rec {
            group_id: 2,
            name: "USED",
            body: Some(int(spec.analog_per_frame)),
        },
        Rec {
            group_id: 2,
            name: "RATE",
            body: Some(flt(spec.rate_hz)),
        },
        Rec {
            group_id: -3,
            name: "EVENT",
            body: None,
        },
        // A zero-length parameter, as Nexus writes them.
        Rec {
            group_id: 3,
            name: "TIMES",
            body: Some((4, vec![2, 0], Vec::new())),
        },
    ];
    let nf = spec.frames.len() as u32;
    if spec.long == LongFrames::Trial {
        let words = |v: u32| {
            let mut d = u16b(p, v as u16).to_vec();
            d.extend(u16b(p, (v >> 16) as u16));
            (2i8, vec![2u8], d)
        };
        recs.push(Rec {
            group_id: -4,
            name: "TRIAL",
            body: None,
        });
        recs.push(Rec {
            group_id: 4,
            name: "ACTUAL_START_FIELD",
            body: Some(words(spec.first_frame as u32)),
        });
        recs.push(Rec {
            group_id: 4,
            name: "ACTUAL_END_FIELD",
            body: Some(words(spec.first_frame as u32 + nf - 1)),
        });
    } else if nf > 65535 {
        recs.push(Rec {
            group_id: 1,
            name: "LONG_FRAMES",
            body: Some(flt(nf as f32)),
        });
    }
    if !l2.is_empty() {
        recs.push(Rec {
            group_id: 1,
            name: "LABELS2",
            body: Some(chars(&[8, l2.len() as u8], l2)),
        });
    }
    for (name, list) in &spec.point_lists {
        recs.push(Rec {
            group_id: 1,
            name,
            body: Some(chars(&[12, list.len() as u8], list)),
        });
    }
    // Parameter section: 2 blocks (blocks 2 and 3), data from block 4.
    let mut params = vec![1u8, 0x50, 2, 83 + p as u8 + 1];
    let last = recs.len() - 1;
    for (i, r) in recs.iter().enumerate() {
        params.push(r.name.len() as u8);
        params.push(r.group_id as u8);
        params.extend(r.name.as_bytes());
        let mut rest = Vec::new();
        match &r.body {
            None => rest.push(0),
            Some((kind, dims, data)) => {
                rest.push(*kind as u8);
                rest.push(dims.len() as u8);
                rest.extend(dims);
                rest.extend(data);
                rest.push(0);
            }
        }
        let off = if i == last { 0 } else { rest.len() as u16 + 2 };
        params.extend(u16b(p, off));
        params.extend(rest);
    }
    assert!(params.len() <= 1024, "test parameter section too long");
    params.resize(1024, 0);

    let mut head = vec![0u8; 512];
    head[0] = 2;
    head[1] = 0x50;
    head[2..4].copy_from_slice(&u16b(p, n as u16));
    head[4..6].copy_from_slice(&u16b(p, spec.analog_per_frame));
    head[6..8].copy_from_slice(&u16b(p, spec.first_frame));
    let last_frame = (spec.first_frame as usize + spec.frames.len())
        .saturating_sub(1)
        .min(65535) as u16;
    head[8..10].copy_from_slice(&u16b(p, last_frame));
    head[12..16].copy_from_slice(&f32b(p, spec.scale));
    head[16..18].copy_from_slice(&u16b(p, 4));
    head[18..20].copy_from_slice(&u16b(p, 1));
    head[20..24].copy_from_slice(&f32b(p, spec.rate_hz));

    let mut out = head;
    out.extend(params);
    for frame in &spec.frames {
        assert_eq!(frame.len(), n);
        for s in frame {
            if float {
                for v in s.xyz {
                    out.extend(f32b(p, v));
                }
                out.extend(f32b(p, s.word as f32));
            } else {
                for v in s.xyz {
                    out.extend(u16b(p, (v / spec.scale).round() as i16 as u16));
                }
                out.extend(u16b(p, s.word as u16));
            }
        }
        for a in 0..spec.analog_per_frame {
            // Analog values that would look like points if they were not skipped.
            if float {
                out.extend(f32b(p, 1000.0 + a as f32));
            } else {
                out.extend(u16b(p, 0x7777));
            }
        }
    }
    out
}

/// A small spec: 3 markers (two labels in LABELS, one in LABELS2), 4 frames, every kind of
/// sample (valid, residual word negative, all zero, residual byte > 127), 5 analog values.
pub fn small_spec(processor: Processor, float: bool) -> C3dSpec {
    let s = |x: f32, y: f32, z: f32, word: i16| Sample { xyz: [x, y, z], word };
    C3dSpec {
        processor,
        scale: if float { -0.01 } else { 0.5 },
        rate_hz: 200.0,
        first_frame: 7,
        labels: vec!["LASI".into(), "RASI".into(), "Robot:EE".into()],
        labels_split: 2,
        units: "mm".into(),
        analog_per_frame: 5,
        long: LongFrames::LongFramesFloat,
        point_lists: Vec::new(),
        frames: vec![
            vec![
                s(100.5, -20.5, 3.0, 0x0210),
                s(1.0, 2.0, 3.0, 0x01c8),
                s(-4.0, 5.5, 600.0, 3),
            ],
            vec![
                s(101.0, -21.0, 3.5, -1),
                s(0.0, 0.0, 0.0, 2),
                s(-4.5, 6.0, 600.5, 3),
            ],
            vec![
                s(0.0, 0.0, 0.0, -1),
                s(1.5, 2.5, 3.5, 0x0180),
                s(-5.0, 6.5, 601.0, 0),
            ],
            vec![
                s(102.0, -22.0, 4.5, 1),
                s(2.0, 3.0, 4.0, 1),
                s(-5.5, 7.0, 601.5, 1),
            ],
        ],
    }
}

pub fn header(sec: i32, nanosec: u32, frame: &str) -> msg::Header {
    msg::Header {
        stamp: msg::Time { sec, nanosec },
        frame_id: frame.into(),
    }
}

pub fn transform(parent: &str, child: &str, sec: i32, t: [f64; 3], q: [f64; 4]) -> msg::TransformStamped {
    msg::TransformStamped {
        header: header(sec, 500, parent),
        child_frame_id: child.into(),
        transform: msg::Transform {
            translation: msg::Vector3 {
                x: t[0],
                y: t[1],
                z: t[2],
            },
            rotation: msg::Quaternion {
                x: q[0],
                y: q[1],
                z: q[2],
                w: q[3],
            },
        },
    }
}

/// A small chunked, zstd-compressed bag with one topic of each supported type and one other.
pub fn write_bag(compression: Option<mcap::Compression>) -> Vec<u8> {
    let mut out = Cursor::new(Vec::new());
    let mut w = mcap::WriteOptions::new()
        .compression(compression)
        .profile("ros2")
        .create(&mut out)
        .unwrap();
    let meta = BTreeMap::new();
    let chan = |w: &mut mcap::Writer<_>, topic: &str, ty: &str| {
        let s = w
            .add_schema(ty, "ros2msg", b"(definition not needed by the reader)")
            .unwrap();
        w.add_channel(s, topic, "cdr", &meta).unwrap()
    };
    let tf = chan(&mut w, "/tf", TF_MESSAGE);
    let ts = chan(&mut w, "/vicon/EE/EE", TRANSFORM_STAMPED);
    let ps = chan(&mut w, "/table_pose", POSE_STAMPED);
    let js = chan(&mut w, "/joint_states", JOINT_STATE);
    let other = chan(&mut w, "/chatter", "std_msgs/msg/String");
    let mut seq = 0;
    let mut put = |w: &mut mcap::Writer<_>, channel_id: u16, t: u64, data: Vec<u8>| {
        seq += 1;
        let h = mcap::records::MessageHeader {
            channel_id,
            sequence: seq,
            log_time: t,
            publish_time: t,
        };
        w.write_to_known_channel(&h, &data).unwrap();
    };
    for i in 0..10u32 {
        let t = 1_000_000_000 + i as u64 * 10_000_000;
        let tfm = msg::TFMessage {
            transforms: vec![
                transform("world", "base", i as i32, [1.0, 2.0, 3.0], [0.0, 0.0, 0.0, 1.0]),
                transform(
                    "base",
                    "tool",
                    i as i32,
                    [0.1 * i as f64, -0.5, 0.25],
                    [0.0, 0.6, 0.0, 0.8],
                ),
            ],
        };
        put(&mut w, tf, t, encode_cdr(&tfm).unwrap());
        let e = transform(
            "vicon_world",
            "EE",
            i as i32,
            [0.5, 0.25 * i as f64, 1.5],
            [1.0, 0.0, 0.0, 0.0],
        );
        put(&mut w, ts, t + 1, encode_cdr(&e).unwrap());
        let p = msg::PoseStamped {
            header: header(i as i32, 7, "vicon_world"),
            pose: msg::Pose {
                position: msg::Vector3 {
                    x: -1.0,
                    y: -2.0,
                    z: i as f64,
                },
                orientation: msg::Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: 1.0,
                    w: 0.0,
                },
            },
        };
        put(&mut w, ps, t + 2, encode_cdr(&p).unwrap());
        let j = msg::JointState {
            header: header(i as i32, 9, ""),
            name: vec!["j1".into(), "j2".into(), "j3".into()],
            position: vec![0.1 * i as f64, -0.2, 0.3],
            velocity: vec![],
            effort: vec![],
        };
        put(&mut w, js, t + 3, encode_cdr(&j).unwrap());
        put(&mut w, other, t + 4, vec![0, 1, 0, 0, 3, 0, 0, 0, b'h', b'i', 0]);
    }
    w.finish().unwrap();
    drop(w);
    out.into_inner()
}

/// User + system CPU seconds of this process (Linux /proc; None elsewhere), so a throughput
/// figure means something on a busy machine.
pub fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split(' ').collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}
