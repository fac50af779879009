//! Hostile and damaged C3D input: every fixture truncated and corrupted at many offsets must
//! give an error (or a valid motion), never a panic; specific damage gets a message that names
//! the file and what is wrong.

mod common;

use std::path::Path;

use common::{fixture, C3D_FIXTURES};
use mocap_retarget::mocap::c3d::parse_c3d;

struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> u64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        self.0 >> 17
    }
}

#[test]
fn truncated_and_corrupted_fixtures_never_panic() {
    let mut rng = Lcg(42);
    for name in C3D_FIXTURES {
        let bytes = std::fs::read(fixture(name)).unwrap();
        let path = Path::new(name);
        // Header word 9 (data block); big-endian in MIPS files, so bound it by the length.
        let block = u16::from_le_bytes([bytes[16], bytes[17]])
            .min(u16::from_be_bytes([bytes[16], bytes[17]]));
        let data_start = ((block as usize).max(1) - 1) * 512;
        let data_start = data_start.min(bytes.len() - 1);
        // Truncations: inside the header, the parameters, the data, and one byte short.
        let mut cuts: Vec<usize> = (0..40).map(|i| i * data_start.max(512) / 40).collect();
        cuts.extend((1..24).map(|i| bytes.len() * i / 24));
        cuts.push(bytes.len() - 1);
        let mut errors = 0;
        for cut in cuts {
            let r = parse_c3d(path, &bytes[..cut]);
            // Short of the data block (header or parameters cut) a file cannot be read: that
            // must be an error, naming the file. Later cuts may end inside trailing padding.
            if cut < data_start {
                assert!(
                    r.is_err(),
                    "{name} cut at {cut} < {data_start} was accepted"
                );
            }
            if let Err(e) = &r {
                errors += 1;
                assert!(
                    e.to_string().contains(name),
                    "error must name the file: {e}"
                );
            }
        }
        assert!(errors > 0, "{name}: no truncation was refused");
        // Corruptions of the header and parameter section (where counts and offsets live).
        for _ in 0..120 {
            let mut b = bytes.clone();
            for _ in 0..1 + rng.next() % 4 {
                let at = (rng.next() as usize) % data_start.max(512).min(b.len());
                b[at] = rng.next() as u8;
            }
            let _ = parse_c3d(path, &b);
        }
    }
}

#[test]
fn specific_damage_is_named() {
    let name = "Eb015pi.c3d";
    let bytes = std::fs::read(fixture(name)).unwrap();
    let path = Path::new(name);
    let msg = |b: &[u8]| parse_c3d(path, b).unwrap_err().to_string();

    let mut b = bytes.clone();
    b[1] = 0x51;
    assert!(msg(&b).contains("not a C3D file"), "{}", msg(&b));

    let mut b = bytes[..4000].to_vec();
    b[0] = 20;
    assert!(msg(&b).contains("past the end"), "{}", msg(&b));

    assert!(msg(&bytes[..100]).contains("512-byte header"));

    // Last frame 65535 with a first frame of 1: far more frames than the file holds.
    let mut b = bytes.clone();
    b[8..10].copy_from_slice(&65535u16.to_le_bytes());
    let m = msg(&b);
    assert!(m.contains("65535 frames") && m.contains("truncated"), "{m}");

    // A label containing a control byte is not text.
    let at = bytes.windows(4).position(|w| w == b"LABE").unwrap();
    let mut b = bytes.clone();
    let label_data = at + 6 + 2 + 2 + 2; // name, offset, type, dims count, 2 dims
    b[label_data + 1] = 0x07;
    let m = msg(&b);
    assert!(m.contains("control character") && m.contains(name), "{m}");
}

#[test]
fn a_billion_frames_in_trial_fields_is_rejected_before_allocating() {
    let motion = mocap_retarget::mocap::synth::synthesize(20, 3, 60.0, 0);
    let mut bytes = mocap_retarget::mocap::c3d::write_c3d(&motion);
    // Patch TRIAL:ACTUAL_END_FIELD to 2^30 frames and the header last frame to 65535.
    let at = bytes
        .windows(16)
        .position(|w| w == b"ACTUAL_END_FIELD")
        .unwrap();
    let data = at + 16 + 2 + 2 + 1; // name, offset, type, ndims, dim
    bytes[data..data + 4].copy_from_slice(&[0, 0, 0, 0x40]);
    bytes[8..10].copy_from_slice(&65535u16.to_le_bytes());
    let err = parse_c3d(Path::new("huge.c3d"), &bytes)
        .unwrap_err()
        .to_string();
    assert!(err.contains("1073741824 frames"), "{err}");
}
