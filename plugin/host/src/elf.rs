//! A whole-file check of an ELF library before `dlopen` maps it.

use std::path::Path;

/// Checks that `path` is a whole ELF file: its header, program headers, every loadable
/// segment's file range and the section header table lie inside the file. Only the layout is
/// checked (64- and 32-bit, either byte order); a file that passes can still fail to load,
/// with the loader's own message. Off Linux nothing is checked.
pub(crate) fn check_elf(path: &Path) -> Result<(), String> {
    if !cfg!(target_os = "linux") {
        return Ok(());
    }
    use std::io::{Read, Seek, SeekFrom};
    // Only the ELF header and the program header table are read (not the whole library,
    // which `dlopen` maps right after).
    let mut file = std::fs::File::open(path).map_err(|e| format!("cannot read it: {e}"))?;
    let size = file
        .metadata()
        .map_err(|e| format!("cannot read it: {e}"))?
        .len();
    let mut read_range = |at: u64, len: u64| -> Result<Vec<u8>, String> {
        let mut buf = vec![0u8; usize::try_from(len).map_err(|_| "range out of bounds")?];
        file.seek(SeekFrom::Start(at))
            .and_then(|_| file.read_exact(&mut buf))
            .map_err(|e| format!("cannot read it: {e}"))?;
        Ok(buf)
    };
    let head = read_range(0, size.min(64))?;
    if head.len() < 16 || &head[..4] != b"\x7fELF" {
        return Err("not an ELF shared library (no ELF header)".into());
    }
    let wide = match head[4] {
        1 => false,
        2 => true,
        c => return Err(format!("not an ELF shared library (class {c})")),
    };
    let little = match head[5] {
        1 => true,
        2 => false,
        d => return Err(format!("not an ELF shared library (data encoding {d})")),
    };
    let field =
        |buf: &[u8], base: u64, at: u64, n: usize| read_field(buf, base, at, n, little, size);
    let read = |at: u64, n: usize| field(&head, 0, at, n);
    // (e_phoff, e_shoff, e_phentsize, e_phnum, e_shentsize, e_shnum) offsets and widths.
    let (phoff, shoff, phentsize, phnum, shentsize, shnum) = if wide {
        (
            read(32, 8)?,
            read(40, 8)?,
            read(54, 2)?,
            read(56, 2)?,
            read(58, 2)?,
            read(60, 2)?,
        )
    } else {
        (
            read(28, 4)?,
            read(32, 4)?,
            read(42, 2)?,
            read(44, 2)?,
            read(46, 2)?,
            read(48, 2)?,
        )
    };
    let inside = |off: u64, len: u64| off.checked_add(len).is_some_and(|end| end <= size);
    let table = phentsize.saturating_mul(phnum);
    if !inside(phoff, table) {
        return Err(format!(
            "truncated or corrupt: its program headers ({phnum} × {phentsize} bytes at {phoff}) lie past the end of the file ({size} bytes)"
        ));
    }
    if shnum > 0 && !inside(shoff, shentsize.saturating_mul(shnum)) {
        return Err(format!(
            "truncated or corrupt: its section headers ({shnum} × {shentsize} bytes at {shoff}) lie past the end of the file ({size} bytes)"
        ));
    }
    // At most 65,535 × 65,535 bytes by the header's field widths, and inside the file.
    let headers = read_range(phoff, table)?;
    for i in 0..phnum {
        let h = phoff + i * phentsize;
        let kind = field(&headers, phoff, h, 4)?;
        if kind != 1 {
            continue; // PT_LOAD only
        }
        let (offset, filesz) = if wide {
            (
                field(&headers, phoff, h + 8, 8)?,
                field(&headers, phoff, h + 32, 8)?,
            )
        } else {
            (
                field(&headers, phoff, h + 4, 4)?,
                field(&headers, phoff, h + 16, 4)?,
            )
        };
        if !inside(offset, filesz) {
            return Err(format!(
                "truncated or corrupt: loadable segment {i} ({filesz} bytes at {offset}) lies past the end of the file ({size} bytes)"
            ));
        }
    }
    Ok(())
}

/// Field `at..at + n` of `buf` (which starts at file offset `base`), in the file's byte
/// order (`little`); `size`, the file's, names how short it is.
fn read_field(
    buf: &[u8],
    base: u64,
    at: u64,
    n: usize,
    little: bool,
    size: u64,
) -> Result<u64, String> {
    let b = at
        .checked_sub(base)
        .and_then(|d| usize::try_from(d).ok())
        .and_then(|i| buf.get(i..i.saturating_add(n)))
        .filter(|b| b.len() == n)
        .ok_or_else(|| {
            format!("truncated: {size} bytes, the ELF layout needs more (offset {at})")
        })?;
    let mut v = 0u64;
    for k in 0..n {
        let byte = if little { b[n - 1 - k] } else { b[k] };
        v = (v << 8) | u64::from(byte);
    }
    Ok(v)
}
