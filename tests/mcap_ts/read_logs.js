// Reads MCAP files with Foxglove's own readers, as a viewer does: McapIndexedReader (the summary, chunk and
// message indexes, then every message through them) and McapStreamReader (every record front to back, CRCs
// validated). Prints one JSON line per file: {"file", "indexed", "streamed", "error"}.
//   node read_logs.js FILE...
"use strict";
const fs = require("node:fs/promises");
const { McapIndexedReader, McapStreamReader } = require("@mcap/core");
const { FileHandleReadable } = require("@mcap/nodejs");
const fzstd = require("fzstd");

const decompressHandlers = {
  zstd: (data, size) => fzstd.decompress(data, new Uint8Array(Number(size))),
};

async function indexedCount(file) {
  const handle = await fs.open(file, "r");
  try {
    const reader = await McapIndexedReader.Initialize({ readable: new FileHandleReadable(handle), decompressHandlers });
    let n = 0;
    for await (const _ of reader.readMessages()) n += 1;
    return n;
  } finally {
    await handle.close();
  }
}

async function streamedCount(file) {
  const reader = new McapStreamReader({ decompressHandlers, validateCrcs: true });
  reader.append(await fs.readFile(file));
  let n = 0;
  let footer = false;
  for (let record; (record = reader.nextRecord()) !== undefined; ) {
    if (record.type === "Message") n += 1;
    if (record.type === "Footer") footer = true;
  }
  if (!footer || !reader.done()) throw new Error("stream ended before the footer");
  return n;
}

(async () => {
  for (const file of process.argv.slice(2)) {
    const out = { file, indexed: null, streamed: null, error: null };
    try {
      out.indexed = await indexedCount(file);
      out.streamed = await streamedCount(file);
    } catch (err) {
      out.error = String(err && err.message ? err.message : err);
    }
    console.log(JSON.stringify(out));
  }
})();
