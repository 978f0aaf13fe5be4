#!/usr/bin/env python3
"""Copies a .wasm module without its DWARF sections (`.debug_*` custom
sections): the release profile keeps line tables for native profiling,
which the page does not need. The `name` section stays, so a panic's
stack trace in the browser console names functions."""

import sys


def leb128(data, pos):
    value, shift = 0, 0
    while True:
        byte = data[pos]
        pos += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if byte < 0x80:
            return value, pos


def strip(data):
    if data[:4] != b"\0asm":
        raise SystemExit("not a wasm module")
    out = bytearray(data[:8])
    pos = 8
    while pos < len(data):
        start = pos
        section_id = data[pos]
        size, body = leb128(data, pos + 1)
        end = body + size
        keep = True
        if section_id == 0:
            name_len, name_at = leb128(data, body)
            name = data[name_at : name_at + name_len].decode("utf-8", "replace")
            keep = not name.startswith(".debug")
        if keep:
            out += data[start:end]
        pos = end
    return bytes(out)


if __name__ == "__main__":
    if len(sys.argv) != 3:
        raise SystemExit("usage: strip_wasm.py IN.wasm OUT.wasm")
    with open(sys.argv[1], "rb") as f:
        data = f.read()
    stripped = strip(data)
    with open(sys.argv[2], "wb") as f:
        f.write(stripped)
    print(f"{sys.argv[2]}: {len(stripped)} bytes ({len(data)} before stripping debug info)")
