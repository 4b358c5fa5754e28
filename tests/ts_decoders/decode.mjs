// Decodes every message of a bag with Foxglove's own TypeScript libraries and prints JSON.
//
//   node decode.mjs BAG        (BAG: a .mcap file or a rosbag2 directory of split .mcap files)
//
// The MCAP reader is @mcap/core (chunks decompressed by @foxglove/wasm-zstd / wasm-lz4), the
// ros2msg schemas stored in the bag are parsed by @foxglove/rosmsg and the CDR payloads read by
// @foxglove/rosmsg2-serialization's MessageReader: what Foxglove does when it opens the bag.
// Output, per topic: its type, the top-level field names, and per message the log time, the
// header stamp (null without a header) and a summary of the message by type (markers and
// their namespaces, string length). tests/test_bag_compat.py compares this with our Python
// reader. A message that fails to decode is named on stderr (file, topic, log time) and the
// exit code is 1.
import { open, readdir, stat } from "node:fs/promises";
import path from "node:path";

import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";
import lz4 from "@foxglove/wasm-lz4";
import zstd from "@foxglove/wasm-zstd";
import { McapIndexedReader } from "@mcap/core";

const decompressHandlers = {
  zstd: (buffer, size) => zstd.decompress(buffer, Number(size)),
  lz4: (buffer, size) => lz4(buffer, Number(size)),
};

/** The bag's .mcap files in split order (name_0.mcap, name_1.mcap, ...). */
async function mcapFiles(bag) {
  if (!(await stat(bag)).isDirectory()) return [bag];
  const index = (name) => Number(/_(\d+)\.mcap$/.exec(name)?.[1] ?? -1);
  const names = (await readdir(bag)).filter((n) => n.endsWith(".mcap"));
  return names.sort((a, b) => index(a) - index(b)).map((n) => path.join(bag, n));
}

/** A summary of a decoded message that the Python side computes the same way. */
function summary(typeName, msg) {
  if (typeName === "visualization_msgs/msg/MarkerArray") {
    return { markers: msg.markers.length,
             namespaces: [...new Set(msg.markers.map((m) => m.ns))].sort() };
  }
  if (typeName === "std_msgs/msg/String") return { length: msg.data.length };
  return null;
}

async function decodeFile(file, topics, errors) {
  const handle = await open(file, "r");
  try {
    const readable = {
      size: async () => BigInt((await handle.stat()).size),
      read: async (offset, size) => {
        const buffer = new Uint8Array(Number(size));
        await handle.read(buffer, 0, buffer.length, Number(offset));
        return buffer;
      },
    };
    const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers });
    const decoders = new Map();
    for (const [id, channel] of reader.channelsById) {
      const schema = reader.schemasById.get(channel.schemaId);
      if (schema.encoding !== "ros2msg" || channel.messageEncoding !== "cdr") {
        throw new Error(`${file}: ${channel.topic}: not ros2msg/cdr`);
      }
      const text = new TextDecoder().decode(schema.data);
      decoders.set(id, { topic: channel.topic, type: schema.name,
                         reader: new MessageReader(parse(text, { ros2: true })) });
    }
    for await (const record of reader.readMessages()) {
      const { topic, type, reader: cdr } = decoders.get(record.channelId);
      let msg;
      try {
        msg = cdr.readMessage(record.data);
      } catch (err) {
        errors.push(`${file}: ${topic} at log time ${record.logTime}: ${err.message}`);
        continue;
      }
      const entry = topics[topic] ??= { type, fields: Object.keys(msg), messages: [] };
      const stamp = msg.header ? [msg.header.stamp.sec, msg.header.stamp.nanosec] : null;
      entry.messages.push({ log_time: record.logTime.toString(), stamp,
                            summary: summary(type, msg) });
    }
  } finally {
    await handle.close();
  }
}

const bag = process.argv[2];
if (!bag) {
  console.error("usage: node decode.mjs BAG (a .mcap file or a rosbag2 directory)");
  process.exit(2);
}
await Promise.all([zstd.isLoaded, lz4.isLoaded]);
const topics = {};
const errors = [];
for (const file of await mcapFiles(bag)) await decodeFile(file, topics, errors);
for (const entry of Object.values(topics)) entry.count = entry.messages.length;
process.stdout.write(JSON.stringify({ topics }) + "\n");
for (const line of errors) console.error(line);
process.exitCode = errors.length ? 1 : 0;
