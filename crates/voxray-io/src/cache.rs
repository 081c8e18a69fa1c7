//! The encoding cache: a coding array on disk, keyed by everything it depends on.
//!
//! File layout (little-endian): magic `VXRYCODE`, format version (u32), the 32-byte key, dims
//! (3 × u64), encoder (u8), bound (f64), the encoding statistics (distance ms, EDC ms, non-empty
//! count, average coherence: f64, f64, u64, f64), payload length (u64), the payload (one byte per
//! voxel), and a 32-byte BLAKE3 checksum of everything before it.
//!
//! Invariant: a cache is never trusted. [`load`] returns a coding only when the magic, version, key,
//! dims, length and checksum all match; anything else is a [`Miss`] and the caller rebuilds. Writes go
//! to a temporary file renamed into place, so a reader never sees half a file.

use std::path::{Path, PathBuf};

use voxray_core::Volume;
use voxray_core::accel::{Coding, EncodeStats, Encoder};
use voxray_core::transfer::TransferFunction;

const MAGIC: &[u8; 8] = b"VXRYCODE";
const VERSION: u32 = 1;
const HEADER: usize = 8 + 4 + 32 + 24 + 1 + 8 + 32 + 8;

/// What a cache entry is for: the data, the transfer function, the encoder and its bound, and the
/// revision of the coding itself ([`voxray_core::accel::CODING_REVISION`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Key(pub [u8; 32]);

impl Key {
    /// The key of a coding of `volume` classified by `tf`, encoded by `encoder` with `bound`.
    pub fn new(volume: &Volume, tf: &TransferFunction, encoder: Encoder, bound: f64) -> Key {
        let mut h = blake3::Hasher::new();
        h.update(b"voxray coding key v1");
        // What the codes mean: a coding from a build that encoded differently is stale.
        h.update(&voxray_core::accel::CODING_REVISION.to_le_bytes());
        // The data: dims, type, stored voxels and value scaling (geometry does not change codes).
        for d in volume.dims() {
            h.update(&(d as u64).to_le_bytes());
        }
        h.update(volume.scalar_type().name().as_bytes());
        hash_voxels(&mut h, volume.scalars());
        h.update(&volume.scaling().slope.to_le_bytes());
        h.update(&volume.scaling().intercept.to_le_bytes());
        h.update(tf.to_json().as_bytes());
        h.update(encoder.name().as_bytes());
        h.update(&bound.to_le_bytes());
        Key(*h.finalize().as_bytes())
    }

    /// Hex form, used as the file name in a cache directory.
    pub fn hex(&self) -> String {
        self.0.iter().map(|b| format!("{b:02x}")).collect()
    }
}

/// Feeds the voxels to `h` as little-endian bytes, a chunk at a time: the same bytes as
/// `encode_scalars(…, Little)` whole, without a copy of the volume.
fn hash_voxels(h: &mut blake3::Hasher, scalars: &voxray_core::Scalars) {
    use voxray_core::Scalars;
    const CHUNK: usize = 1 << 16;
    let mut bytes = Vec::new();
    macro_rules! feed {
        ($v:expr) => {
            for c in $v.chunks(CHUNK) {
                bytes.clear();
                bytes.extend(c.iter().flat_map(|x| x.to_le_bytes()));
                h.update(&bytes);
            }
        };
    }
    match scalars {
        Scalars::U8(v) => {
            h.update(v);
        }
        Scalars::I8(v) => feed!(v),
        Scalars::U16(v) => feed!(v),
        Scalars::I16(v) => feed!(v),
        Scalars::U32(v) => feed!(v),
        Scalars::I32(v) => feed!(v),
        Scalars::U64(v) => feed!(v),
        Scalars::I64(v) => feed!(v),
        Scalars::F32(v) => feed!(v),
        Scalars::F64(v) => feed!(v),
    }
}

/// Why a cache file was not used.
#[derive(Debug, PartialEq, Eq)]
pub enum Miss {
    /// No such file.
    Absent,
    /// A file for other data, transfer function, encoder or bound.
    Stale,
    /// Wrong magic, version or checksum, or inconsistent sizes.
    Corrupt(String),
    /// Shorter than its header says.
    Truncated,
}

/// The default cache directory: `$VOXRAY_CACHE_DIR`, else `$XDG_CACHE_HOME/voxray`, else
/// `$HOME/.cache/voxray`, else a `voxray-cache` folder in the system temporary directory.
pub fn default_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("VOXRAY_CACHE_DIR") {
        return PathBuf::from(d);
    }
    if let Some(d) = std::env::var_os("XDG_CACHE_HOME") {
        return PathBuf::from(d).join("voxray");
    }
    if let Some(h) = std::env::var_os("HOME") {
        return PathBuf::from(h).join(".cache/voxray");
    }
    std::env::temp_dir().join("voxray-cache")
}

/// The file a key is cached under in `dir`.
pub fn path_in(dir: &Path, key: &Key) -> PathBuf {
    dir.join(format!("{}.edc", &key.hex()[..32]))
}

/// Writes `coding` under `key` to `path`, atomically.
pub fn save(path: &Path, key: &Key, coding: &Coding) -> std::io::Result<()> {
    let codes = coding.linear_codes();
    let mut b = Vec::with_capacity(HEADER + codes.len() + 32);
    b.extend_from_slice(MAGIC);
    b.extend_from_slice(&VERSION.to_le_bytes());
    b.extend_from_slice(&key.0);
    for d in coding.dims() {
        b.extend_from_slice(&(d as u64).to_le_bytes());
    }
    b.push(encoder_code(coding.encoder()));
    b.extend_from_slice(&coding.bound().to_le_bytes());
    let s = coding.stats();
    b.extend_from_slice(&s.distance_ms.to_le_bytes());
    b.extend_from_slice(&s.edc_ms.to_le_bytes());
    b.extend_from_slice(&s.non_empty.to_le_bytes());
    b.extend_from_slice(&s.avg_coherence.to_le_bytes());
    b.extend_from_slice(&(codes.len() as u64).to_le_bytes());
    b.extend_from_slice(&codes);
    let sum = blake3::hash(&b);
    b.extend_from_slice(sum.as_bytes());
    if let Some(dir) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        // Private: the codes say what the data hold.
        let mut builder = std::fs::DirBuilder::new();
        builder.recursive(true);
        #[cfg(unix)]
        std::os::unix::fs::DirBuilderExt::mode(&mut builder, 0o700);
        builder.create(dir)?;
    }
    // Replace only a regular file (or nothing): never a device, a FIFO or a directory someone put
    // where an entry goes.
    if let Some(kind) = crate::common::not_regular(path) {
        return Err(std::io::Error::other(format!("{} is {kind}, not a cache entry; left alone", path.display())));
    }
    crate::common::write_atomic(path, &b)
}

fn encoder_code(e: Encoder) -> u8 {
    match e {
        Encoder::None => 0,
        Encoder::Taylor => 1,
        Encoder::Brute => 2,
        Encoder::Dir26 => 3,
    }
}

/// Reads the coding cached at `path` if it is intact and was made for `key` and `dims`.
///
/// Only a regular file is read (a FIFO, device or directory in its place is a [`Miss::Corrupt`]),
/// and only when its length is the one `dims` make: a cache file is never read past that.
pub fn load(path: &Path, key: &Key, dims: [usize; 3]) -> Result<Coding, Miss> {
    let voxels = dims.iter().try_fold(1u64, |a, &d| a.checked_mul(d as u64)).ok_or(Miss::Stale)?;
    let whole = voxels.checked_add(HEADER as u64 + 32).ok_or(Miss::Stale)?;
    let (file, len) = match crate::common::open_regular(path, &crate::ReadOptions::with_budget(u64::MAX)) {
        Ok(f) => f,
        Err(crate::ReadError::Io { source, .. }) if source.kind() == std::io::ErrorKind::NotFound => {
            return Err(Miss::Absent);
        }
        Err(e) => return Err(Miss::Corrupt(e.to_string())),
    };
    if len < whole {
        return Err(Miss::Truncated);
    }
    if len > whole {
        return Err(Miss::Corrupt(format!("{len} bytes where a coding of {voxels} voxels takes {whole}")));
    }
    let b = crate::common::read_up_to(path, file, whole).map_err(|e| Miss::Corrupt(e.to_string()))?;
    if b.len() < HEADER + 32 {
        return Err(Miss::Truncated);
    }
    if &b[..8] != MAGIC {
        return Err(Miss::Corrupt("not a voxray coding file".into()));
    }
    let u64_at = |o: usize| u64::from_le_bytes(b[o..o + 8].try_into().unwrap_or([0; 8]));
    let f64_at = |o: usize| f64::from_le_bytes(b[o..o + 8].try_into().unwrap_or([0; 8]));
    let version = u32::from_le_bytes(b[8..12].try_into().unwrap_or([0; 4]));
    if version != VERSION {
        return Err(Miss::Stale);
    }
    if b[12..44] != key.0 {
        return Err(Miss::Stale);
    }
    let file_dims = [u64_at(44), u64_at(52), u64_at(60)];
    if file_dims != dims.map(|d| d as u64) {
        return Err(Miss::Stale);
    }
    let encoder = match b[68] {
        0 => Encoder::None,
        1 => Encoder::Taylor,
        2 => Encoder::Brute,
        3 => Encoder::Dir26,
        _ => return Err(Miss::Corrupt("unknown encoder".into())),
    };
    let bound = f64_at(69);
    let stats =
        EncodeStats { distance_ms: f64_at(77), edc_ms: f64_at(85), non_empty: u64_at(93), avg_coherence: f64_at(101) };
    let len = u64_at(109);
    let expected = dims.iter().product::<usize>() as u64;
    if len != expected {
        return Err(Miss::Corrupt(format!("payload of {len} bytes for {expected} voxels")));
    }
    let end = HEADER + len as usize;
    if b.len() < end + 32 {
        return Err(Miss::Truncated);
    }
    if b.len() > end + 32 {
        return Err(Miss::Corrupt("trailing bytes".into()));
    }
    if blake3::hash(&b[..end]).as_bytes() != &b[end..end + 32] {
        return Err(Miss::Corrupt("checksum mismatch".into()));
    }
    Coding::from_parts(dims, b[HEADER..end].to_vec(), encoder, bound, stats)
        .ok_or_else(|| Miss::Corrupt("sizes disagree".into()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use voxray_core::{phantom, transfer};

    fn setup() -> (Volume, TransferFunction, Coding, Key) {
        let v = phantom::shepp_logan(24);
        let tf = phantom::default_transfer();
        let o = transfer::classify(&v, &tf);
        let c = Coding::build(&o, Encoder::Taylor, 0.015);
        let k = Key::new(&v, &tf, Encoder::Taylor, 0.015);
        (v, tf, c, k)
    }

    #[test]
    fn round_trip_and_every_kind_of_damage_is_detected() {
        let dir = tempfile::tempdir().unwrap();
        let (v, tf, c, k) = setup();
        let p = path_in(dir.path(), &k);
        assert_eq!(load(&p, &k, v.dims()), Err(Miss::Absent));
        save(&p, &k, &c).unwrap();
        assert_eq!(load(&p, &k, v.dims()).unwrap(), c);

        // A stale key: another bound, another transfer function.
        let other = Key::new(&v, &tf, Encoder::Taylor, 0.02);
        assert_ne!(other, k);
        assert_eq!(load(&p, &other, v.dims()), Err(Miss::Stale));
        let tf2 = TransferFunction::ramp(10.0, 100.0, 0.3);
        assert_eq!(load(&p, &Key::new(&v, &tf2, Encoder::Taylor, 0.015), v.dims()), Err(Miss::Stale));

        // A flipped byte anywhere in the payload or header.
        let good = std::fs::read(&p).unwrap();
        for at in [HEADER + 10, HEADER + good.len() / 3, 110] {
            let mut bad = good.clone();
            bad[at] ^= 0x40;
            std::fs::write(&p, &bad).unwrap();
            assert!(matches!(load(&p, &k, v.dims()), Err(Miss::Corrupt(_)) | Err(Miss::Stale)), "flip at {at}");
        }
        // A truncated file.
        std::fs::write(&p, &good[..good.len() - 100]).unwrap();
        assert_eq!(load(&p, &k, v.dims()), Err(Miss::Truncated));
        std::fs::write(&p, &good[..20]).unwrap();
        assert_eq!(load(&p, &k, v.dims()), Err(Miss::Truncated));
    }

    #[test]
    fn the_key_hashes_the_voxels_as_their_little_endian_bytes() {
        // The chunked hash feeds the hasher exactly what encoding the volume whole would.
        for s in [
            voxray_core::Scalars::U16((0..200_000u32).map(|i| (i * 7) as u16).collect()),
            voxray_core::Scalars::F32((0..70_000).map(|i| i as f32 * 0.5).collect()),
            voxray_core::Scalars::I8((0..1000).map(|i| ((i % 200) as i16 - 100) as i8).collect()),
        ] {
            let mut chunked = blake3::Hasher::new();
            hash_voxels(&mut chunked, &s);
            let whole = blake3::hash(&crate::common::encode_scalars(&s, crate::Endian::Little));
            assert_eq!(chunked.finalize(), whole);
        }
    }

    #[test]
    fn the_key_follows_the_data() {
        let (v, tf, _, k) = setup();
        let mut other = phantom::shepp_logan(24);
        assert_eq!(Key::new(&other, &tf, Encoder::Taylor, 0.015), k);
        other = phantom::shepp_logan(25);
        assert_ne!(Key::new(&other, &tf, Encoder::Taylor, 0.015), k);
        assert_ne!(Key::new(&v, &tf, Encoder::Brute, 0.015), k);
    }
}
