// An independent MCAP reader for the tests: Foxglove's TypeScript @mcap/core (with fzstd).
// Usage: node read_mcap.mjs FILE  -> JSON on stdout:
//   {stream: {topic: {count, schema, encoding, first, last}}, indexed: {...} | null,
//    statistics: {messageCount, start, end, channelMessageCounts} | null, errors: [...]}
// Times are decimal strings of ns (BigInt). NODE_PATH must point at the node_modules
// that hold @mcap/core and fzstd (.ci/run installs them outside the package).
import { readFileSync } from "node:fs";
import { createRequire } from "node:module";

const require = createRequire(import.meta.url);
const { McapStreamReader, McapIndexedReader } = require("@mcap/core");
const { decompress } = require("fzstd");

const file = process.argv[2];
const bytes = new Uint8Array(readFileSync(file));
const decompressHandlers = {
  zstd: (data, size) => decompress(data, new Uint8Array(Number(size))),
};
const out = { stream: {}, indexed: null, statistics: null, errors: [] };

function add(acc, topic, schema, encoding, logTime) {
  const c = (acc[topic] ??= { count: 0, schema, encoding, first: null, last: null });
  c.count += 1;
  const t = logTime.toString();
  if (c.first === null || logTime < BigInt(c.first)) c.first = t;
  if (c.last === null || logTime > BigInt(c.last)) c.last = t;
}

// 1. non-seeking: every record from the start (validating CRCs)
try {
  const reader = new McapStreamReader({ decompressHandlers, validateCrcs: true });
  reader.append(bytes);
  const channels = new Map();
  const schemas = new Map();
  for (let rec; (rec = reader.nextRecord()); ) {
    if (rec.type === "Schema") schemas.set(rec.id, rec);
    else if (rec.type === "Channel") channels.set(rec.id, rec);
    else if (rec.type === "Message") {
      const ch = channels.get(rec.channelId);
      const sc = ch ? schemas.get(ch.schemaId) : undefined;
      add(out.stream, ch ? ch.topic : `<${rec.channelId}>`, sc ? sc.name : "", sc ? sc.encoding : "", rec.logTime);
    }
  }
  if (!reader.done()) out.errors.push("stream: the reader did not reach the end");
} catch (e) {
  out.errors.push(`stream: ${e.message}`);
}

// 2. seeking: the summary and its indexes
try {
  const readable = {
    size: async () => BigInt(bytes.length),
    read: async (offset, length) => bytes.subarray(Number(offset), Number(offset + length)),
  };
  const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers });
  const st = reader.statistics;
  if (st) {
    const cmc = {};
    for (const [id, n] of st.channelMessageCounts) cmc[reader.channelsById.get(id).topic] = n.toString();
    out.statistics = {
      messageCount: st.messageCount.toString(),
      start: st.messageStartTime.toString(),
      end: st.messageEndTime.toString(),
      channelMessageCounts: cmc,
    };
  }
  out.indexed = {};
  for await (const m of reader.readMessages()) {
    const ch = reader.channelsById.get(m.channelId);
    const sc = reader.schemasById.get(ch.schemaId);
    add(out.indexed, ch.topic, sc ? sc.name : "", sc ? sc.encoding : "", m.logTime);
  }
} catch (e) {
  out.errors.push(`indexed: ${e.message}`);
}
process.stdout.write(JSON.stringify(out));
