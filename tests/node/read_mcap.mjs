// Reads MCAP files with Foxglove's own MCAP library (@mcap/core), an implementation independent
// of the Python one rafnn writes with, and prints one JSON summary per file (one line each).
//
//   node tests/node/read_mcap.mjs LOG.mcap [LOG.mcap ...]
//
// Each file is opened with McapIndexedReader (the reader the Foxglove app uses for indexed
// files: footer, summary, chunk indexes, message indexes) and every message is read through the
// index; the reader itself refuses a message whose log time differs from its message-index
// entry. The file is then read again front to back with McapStreamReader (no index), and this
// script checks what the two readings and the summary must agree on: per channel the message
// count, the first and last log time; the statistics' counts, message start and end time; each
// chunk index's message start and end time against the messages of that chunk; log-time order.
// Times are printed as decimal strings (nanoseconds, exact: they exceed 2^53).
// Exit 0 when every file agrees, 1 (with "error: FILE: what" on stderr) otherwise.
import { open, readFile } from "node:fs/promises";
import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import { FileHandleReadable } from "@mcap/nodejs";
import { loadDecompressHandlers } from "@mcap/support";

class Disagreement extends Error {}

function check(condition, message) {
  if (!condition) throw new Disagreement(message);
}

function tally(byChannel, channelId, logTime) {
  const entry = byChannel.get(channelId);
  if (entry === undefined) {
    byChannel.set(channelId, { count: 1, first: logTime, last: logTime });
  } else {
    entry.count += 1;
    if (logTime < entry.first) entry.first = logTime;
    if (logTime > entry.last) entry.last = logTime;
  }
}

async function readIndexed(path, decompressHandlers) {
  const handle = await open(path, "r");
  try {
    const reader = await McapIndexedReader.Initialize({ readable: new FileHandleReadable(handle), decompressHandlers });
    const byChannel = new Map();
    let previous;
    for await (const message of reader.readMessages()) {
      const inOrder = previous === undefined || message.logTime >= previous;
      check(inOrder, `messages out of log-time order at ${message.logTime}`);
      previous = message.logTime;
      tally(byChannel, message.channelId, message.logTime);
    }
    return { reader, byChannel };
  } finally {
    await handle.close();
  }
}

function readStreamed(bytes, decompressHandlers) {
  const reader = new McapStreamReader({ decompressHandlers, includeChunks: true });
  reader.append(bytes);
  const byChannel = new Map();
  const chunks = []; // per chunk: its own start/end time fields and its messages' times
  let chunk;
  for (let record; (record = reader.nextRecord()); ) {
    if (record.type === "Chunk") {
      chunk = { start: record.messageStartTime, end: record.messageEndTime, first: undefined, last: undefined };
      chunks.push(chunk);
    } else if (record.type === "Message") {
      tally(byChannel, record.channelId, record.logTime);
      if (chunk !== undefined) {
        if (chunk.first === undefined || record.logTime < chunk.first) chunk.first = record.logTime;
        if (chunk.last === undefined || record.logTime > chunk.last) chunk.last = record.logTime;
      }
    } else if (record.type === "DataEnd") {
      chunk = undefined;
    }
  }
  check(reader.done(), "the file does not end with a complete footer and magic");
  return { byChannel, chunks };
}

async function summarise(path, decompressHandlers) {
  const { reader, byChannel } = await readIndexed(path, decompressHandlers);
  const streamed = readStreamed(await readFile(path), decompressHandlers);
  const topics = {};
  let total = 0;
  let first;
  let last;
  for (const [id, channel] of reader.channelsById) {
    const indexed = byChannel.get(id) ?? { count: 0 };
    const sequential = streamed.byChannel.get(id) ?? { count: 0 };
    check(
      indexed.count === sequential.count && indexed.first === sequential.first && indexed.last === sequential.last,
      `channel ${channel.topic}: ${indexed.count} messages through the index, ${sequential.count} in the file`,
    );
    const statistics = reader.statistics?.channelMessageCounts.get(id) ?? 0n;
    check(
      statistics === BigInt(indexed.count),
      `channel ${channel.topic}: statistics count ${statistics}, read ${indexed.count}`,
    );
    if (indexed.count === 0) continue;
    const previous = topics[channel.topic];
    check(previous === undefined, `topic ${channel.topic} on more than one channel`);
    topics[channel.topic] = {
      count: indexed.count,
      first_log_time: String(indexed.first),
      last_log_time: String(indexed.last),
      message_encoding: channel.messageEncoding,
      schema: reader.schemasById.get(channel.schemaId)?.name ?? "",
    };
    total += indexed.count;
    if (first === undefined || indexed.first < first) first = indexed.first;
    if (last === undefined || indexed.last > last) last = indexed.last;
  }
  for (const id of streamed.byChannel.keys()) {
    check(reader.channelsById.has(id), `messages on channel ${id}, which the summary lacks`);
  }
  const statistics = reader.statistics;
  check(statistics !== undefined, "no statistics record");
  check(statistics.messageCount === BigInt(total), `statistics: ${statistics.messageCount} messages, read ${total}`);
  if (total > 0) {
    const { messageStartTime, messageEndTime } = statistics;
    check(messageStartTime === first, `statistics: message start time ${messageStartTime}, first message ${first}`);
    check(messageEndTime === last, `statistics: message end time ${messageEndTime}, last message ${last}`);
  }
  const chunkCount = streamed.chunks.length;
  check(reader.chunkIndexes.length === chunkCount, `${reader.chunkIndexes.length} chunk indexes, ${chunkCount} chunks`);
  const indexes = [...reader.chunkIndexes].sort((a, b) => (a.chunkStartOffset < b.chunkStartOffset ? -1 : 1));
  streamed.chunks.forEach((chunk, i) => {
    const index = indexes[i];
    check(
      chunk.start === chunk.first && chunk.end === chunk.last,
      `chunk ${i + 1}: message times ${chunk.start}..${chunk.end} recorded, ${chunk.first}..${chunk.last} in it`,
    );
    check(
      index.messageStartTime === chunk.first && index.messageEndTime === chunk.last,
      `chunk index ${i + 1}: message times ${index.messageStartTime}..${index.messageEndTime}, ` +
        `${chunk.first}..${chunk.last} in the chunk`,
    );
  });
  return {
    path,
    profile: reader.header.profile,
    library: reader.header.library,
    message_count: total,
    chunk_count: reader.chunkIndexes.length,
    attachment_count: reader.attachmentIndexes.length,
    metadata: reader.metadataIndexes.map((index) => index.name),
    message_start_time: total > 0 ? String(first) : null,
    message_end_time: total > 0 ? String(last) : null,
    topics,
  };
}

const paths = process.argv.slice(2);
if (paths.length === 0) {
  process.stderr.write("usage: node read_mcap.mjs LOG.mcap [LOG.mcap ...]\n");
  process.exit(2);
}
const decompressHandlers = await loadDecompressHandlers();
let failed = false;
for (const path of paths) {
  try {
    process.stdout.write(JSON.stringify(await summarise(path, decompressHandlers)) + "\n");
  } catch (error) {
    failed = true;
    process.stderr.write(`error: ${path}: ${error instanceof Error ? error.message : String(error)}\n`);
  }
}
process.exit(failed ? 1 : 0);
