// Server-Sent Events over fetch (EventSource cannot send an Authorization header): parses the stream,
// hands each event to `onEvent`, and reconnects with Last-Event-ID until the job's terminal event.

const RECONNECT_MS = 1000;

function sleep(ms, signal) {
  return new Promise((resolve) => {
    const t = setTimeout(resolve, ms);
    signal?.addEventListener('abort', () => { clearTimeout(t); resolve(); }, { once: true });
  });
}

// Follows `url` until an event named `terminal` arrives, `signal` aborts, or the server refuses (4xx).
// `headers()` is called on every (re)connection, so a changed API key is picked up.
export async function followEvents(url, { headers, onEvent, onError, onConnect, signal }) {
  let lastId = null;
  let retry = RECONNECT_MS;
  while (!signal?.aborted) {
    try {
      const h = new Headers(headers());
      h.set('Accept', 'text/event-stream');
      if (lastId !== null) h.set('Last-Event-ID', lastId);
      const resp = await fetch(url, { headers: h, signal, cache: 'no-store' });
      if (resp.status >= 400 && resp.status < 500 && resp.status !== 429) {
        onError?.(resp);
        return;
      }
      if (!resp.ok || !resp.body) throw new Error(`event stream answered ${resp.status}`);
      onConnect?.();
      const reader = resp.body.pipeThrough(new TextDecoderStream()).getReader();
      let buffer = '';
      let event = { name: 'message', data: [], id: null };
      for (;;) {
        const { value, done } = await reader.read();
        if (done) break;
        buffer += value;
        let nl;
        while ((nl = buffer.indexOf('\n')) >= 0) {
          let line = buffer.slice(0, nl);
          buffer = buffer.slice(nl + 1);
          if (line.endsWith('\r')) line = line.slice(0, -1);
          if (line === '') {
            if (event.id !== null) lastId = event.id;
            if (event.data.length) {
              onEvent({ name: event.name, id: event.id, data: event.data.join('\n') });
              if (event.name === 'terminal') return;
            }
            event = { name: 'message', data: [], id: null };
            continue;
          }
          if (line.startsWith(':')) continue; // keep-alive comment
          const colon = line.indexOf(':');
          const field = colon < 0 ? line : line.slice(0, colon);
          let val = colon < 0 ? '' : line.slice(colon + 1);
          if (val.startsWith(' ')) val = val.slice(1);
          if (field === 'event') event.name = val;
          else if (field === 'data') event.data.push(val);
          else if (field === 'id' && !val.includes('\0')) event.id = val;
          else if (field === 'retry' && /^\d+$/.test(val)) retry = Number(val);
        }
      }
    } catch (e) {
      if (signal?.aborted) return;
    }
    await sleep(retry, signal);
  }
}
