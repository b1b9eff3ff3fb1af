// The dashboard's fetch-based SSE reader: events split across chunks, comments, multi-line data, and a
// dropped connection resumed with Last-Event-ID until the terminal event.
import assert from 'node:assert/strict';
import test from 'node:test';

import { followEvents } from '../../templates/dashboard/sse.js';

function streamOf(chunks) {
  return new ReadableStream({
    start(c) {
      for (const s of chunks) c.enqueue(new TextEncoder().encode(s));
      c.close();
    },
  });
}

test('events parse across chunks and the stream resumes after the last id', async () => {
  const requests = [];
  const answers = [
    // The first connection drops after event 2, in the middle of event 3.
    [': keep-alive\n\nid: 1\nevent: progress\ndata: {"p":', '0.5}\n\nid: 2\r\nevent: warning\r\n',
      'data: line one\r\ndata: line two\r\n\r\nid: 3\nevent: prog'],
    ['retry: 10\n\nid: 3\nevent: progress\ndata: {"p":1}\n\nid: 4\nevent: terminal\ndata: {}\n\n'],
  ];
  globalThis.fetch = async (url, init) => {
    requests.push({ url, auth: init.headers.get('Authorization'), last: init.headers.get('Last-Event-ID') });
    return new Response(streamOf(answers.shift()), { status: 200 });
  };
  const seen = [];
  await followEvents('/v1/jobs/j/events', {
    headers: () => ({ Authorization: 'Bearer k' }),
    onEvent: (e) => seen.push([e.id, e.name, e.data]),
  });
  assert.deepEqual(seen, [
    ['1', 'progress', '{"p":0.5}'],
    ['2', 'warning', 'line one\nline two'],
    ['3', 'progress', '{"p":1}'],
    ['4', 'terminal', '{}'],
  ]);
  assert.deepEqual(requests.map((r) => [r.auth, r.last]), [['Bearer k', null], ['Bearer k', '2']]);
});

test('a refusal ends the stream without retrying', async () => {
  let calls = 0;
  globalThis.fetch = async () => { calls += 1; return new Response('{}', { status: 401 }); };
  let refused = null;
  await followEvents('/x', { headers: () => ({}), onEvent: () => {}, onError: (r) => { refused = r.status; } });
  assert.equal(refused, 401);
  assert.equal(calls, 1);
});
