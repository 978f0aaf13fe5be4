// A small reader of NumPy .npz archives (zip of .npy files, stored or
// deflated), for the demo page (scene and camera files) and the browser
// tests (golden fixtures). Little-endian dtypes u1, b1, i4, i8, f4, f8.

const decoder = new TextDecoder();

async function inflateRaw(bytes) {
  const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream('deflate-raw'));
  return new Uint8Array(await new Response(stream).arrayBuffer());
}

/** The entries of a zip archive: Map name -> Uint8Array (decompressed). */
async function unzip(buffer) {
  const bytes = new Uint8Array(buffer);
  const dv = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  // End of central directory: the last signature 0x06054b50.
  let eocd = -1;
  for (let i = bytes.length - 22; i >= Math.max(0, bytes.length - 22 - 65535); i--) {
    if (dv.getUint32(i, true) === 0x06054b50) { eocd = i; break; }
  }
  if (eocd < 0) throw new Error('npz: not a zip archive (no end of central directory)');
  let entries = dv.getUint16(eocd + 10, true);
  let offset = dv.getUint32(eocd + 16, true);
  // zip64: the real values sit in the zip64 end record.
  if (entries === 0xffff || offset === 0xffffffff) {
    const loc = eocd - 20;
    if (loc < 0 || dv.getUint32(loc, true) !== 0x07064b50) throw new Error('npz: bad zip64 locator');
    const rec = Number(dv.getBigUint64(loc + 8, true));
    entries = Number(dv.getBigUint64(rec + 32, true));
    offset = Number(dv.getBigUint64(rec + 48, true));
  }
  const out = new Map();
  for (let e = 0; e < entries; e++) {
    if (dv.getUint32(offset, true) !== 0x02014b50) throw new Error('npz: bad central directory');
    const method = dv.getUint16(offset + 10, true);
    let csize = dv.getUint32(offset + 20, true);
    const nameLen = dv.getUint16(offset + 28, true);
    const extraLen = dv.getUint16(offset + 30, true);
    const commentLen = dv.getUint16(offset + 32, true);
    let local = dv.getUint32(offset + 42, true);
    const name = decoder.decode(bytes.subarray(offset + 46, offset + 46 + nameLen));
    // zip64 extra field: sizes and offset that overflowed 32 bits, in order.
    let x = offset + 46 + nameLen;
    const xEnd = x + extraLen;
    let usize = dv.getUint32(offset + 24, true);
    while (x + 4 <= xEnd) {
      const tag = dv.getUint16(x, true);
      const len = dv.getUint16(x + 2, true);
      if (tag === 1) {
        let p = x + 4;
        if (usize === 0xffffffff) { usize = Number(dv.getBigUint64(p, true)); p += 8; }
        if (csize === 0xffffffff) { csize = Number(dv.getBigUint64(p, true)); p += 8; }
        if (local === 0xffffffff) { local = Number(dv.getBigUint64(p, true)); }
      }
      x += 4 + len;
    }
    if (dv.getUint32(local, true) !== 0x04034b50) throw new Error(`npz: bad local header of ${name}`);
    const start = local + 30 + dv.getUint16(local + 26, true) + dv.getUint16(local + 28, true);
    const data = bytes.subarray(start, start + csize);
    if (method === 0) out.set(name, data);
    else if (method === 8) out.set(name, await inflateRaw(data));
    else throw new Error(`npz: ${name} uses zip method ${method} (stored or deflate only)`);
    offset += 46 + nameLen + extraLen + commentLen;
  }
  return out;
}

/** One .npy file: { dtype, shape, data } with data a typed array. */
export function readNpy(bytes, name = 'array') {
  if (bytes.length < 10 || bytes[0] !== 0x93 || decoder.decode(bytes.subarray(1, 6)) !== 'NUMPY') {
    throw new Error(`npz: ${name} is not a .npy file`);
  }
  const dv = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  const major = bytes[6];
  const headerLen = major === 1 ? dv.getUint16(8, true) : dv.getUint32(8, true);
  const headerStart = major === 1 ? 10 : 12;
  const header = decoder.decode(bytes.subarray(headerStart, headerStart + headerLen));
  const descr = /'descr':\s*'([^']*)'/.exec(header)?.[1];
  const fortran = /'fortran_order':\s*(True|False)/.exec(header)?.[1];
  const shapeText = /'shape':\s*\(([^)]*)\)/.exec(header)?.[1];
  if (descr === undefined || fortran === undefined || shapeText === undefined) {
    throw new Error(`npz: ${name} has an unreadable header: ${header}`);
  }
  if (fortran === 'True') throw new Error(`npz: ${name} is Fortran-ordered`);
  const shape = shapeText.split(',').map((s) => s.trim()).filter((s) => s !== '').map(Number);
  const count = shape.reduce((a, b) => a * b, 1);
  const raw = bytes.slice(headerStart + headerLen); // aligned copy
  const buf = raw.buffer;
  let data;
  switch (descr) {
    case '|u1': case '<u1': case '|b1': data = new Uint8Array(buf, 0, count); break;
    case '<f4': data = new Float32Array(buf, 0, count); break;
    case '<f8': data = new Float64Array(buf, 0, count); break;
    case '<i4': data = new Int32Array(buf, 0, count); break;
    case '<i8': data = Float64Array.from(new BigInt64Array(buf, 0, count), Number); break;
    default: throw new Error(`npz: ${name} has dtype ${descr} (u1, b1, i4, i8, f4, f8 only)`);
  }
  return { dtype: descr, shape, data };
}

/** An .npz archive's arrays: Map key (file name without .npy) -> { dtype, shape, data }. */
export async function readNpz(buffer) {
  const files = await unzip(buffer);
  const out = new Map();
  for (const [name, bytes] of files) {
    if (!name.endsWith('.npy')) continue;
    out.set(name.slice(0, -4), readNpy(bytes, name));
  }
  return out;
}

/** The arrays of `key` as a Float32Array (converting other dtypes). */
export function asFloat32(array) {
  return array.data instanceof Float32Array ? array.data : Float32Array.from(array.data);
}
