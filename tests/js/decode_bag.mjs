// Decode every message of a ROS 2 bag's MCAP file the way Foxglove does: @mcap/core reads the
// records, @foxglove/rosmsg parses each schema's ros2msg text, @foxglove/rosmsg2-serialization
// decodes each message's CDR bytes.
//   node tests/js/decode_bag.mjs BAG.mcap  ->  one JSON object on stdout:
//   {"schemas": {name: encoding}, "encodings": {topic: message encoding},
//    "topics": {topic: count}, "estimates": [{topic, stamp: [sec, nanosec], x, y, covariance}],
//    "rss": [[uav_id, seq, x, y, rss_db]], "markers": {topic: marker count}}
// A message that does not decode, or decodes to less than it holds, is an exception (exit 1).
import { readFileSync } from "node:fs";

import { McapStreamReader } from "@mcap/core";
import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";

const path = process.argv[2];
const stream = new McapStreamReader({ validateCrcs: true });
stream.append(readFileSync(path));

const schemas = new Map(); // id -> {name, encoding, reader}
const channels = new Map(); // id -> {topic, schema, encoding}
const out = { schemas: {}, encodings: {}, topics: {}, estimates: [], rss: [], markers: {} };
let footer = false;

for (let record; (record = stream.nextRecord()); ) {
  if (record.type === "Schema") {
    const text = new TextDecoder().decode(record.data);
    const reader = new MessageReader(parse(text, { ros2: true }));
    schemas.set(record.id, { name: record.name, encoding: record.encoding, reader });
    out.schemas[record.name] = record.encoding;
  } else if (record.type === "Channel") {
    channels.set(record.id, { topic: record.topic, schema: record.schemaId,
                              encoding: record.messageEncoding });
    out.encodings[record.topic] = record.messageEncoding;
  } else if (record.type === "Message") {
    const channel = channels.get(record.channelId);
    const schema = schemas.get(channel.schema);
    const msg = schema.reader.readMessage(record.data);
    out.topics[channel.topic] = (out.topics[channel.topic] ?? 0) + 1;
    take(channel.topic, schema.name, msg);
  } else if (record.type === "Footer") {
    footer = true;
  }
}
if (!footer || !stream.done()) {
  throw new Error(`${path}: no footer, or bytes left after it`);
}
process.stdout.write(JSON.stringify(out) + "\n");

function take(topic, type, msg) {
  if (type === "geometry_msgs/msg/PoseWithCovarianceStamped") {
    const p = msg.pose.pose.position;
    out.estimates.push({ topic, stamp: [msg.header.stamp.sec, msg.header.stamp.nanosec],
                         x: p.x, y: p.y, covariance: Array.from(msg.pose.covariance) });
  } else if (type === "swarm_msgs/msg/RssSample") {
    out.rss.push([msg.uav_id, Number(msg.seq), msg.x, msg.y, msg.rss_db]);
  } else if (type === "visualization_msgs/msg/MarkerArray") {
    out.markers[topic] = (out.markers[topic] ?? 0) + msg.markers.length;
  }
}
