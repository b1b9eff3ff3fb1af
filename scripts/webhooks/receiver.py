"""A webhook receiver for the service tests. Every delivery is checked with the `standardwebhooks`
package (the Standard Webhooks reference library, not the service's own code): the genuine request must
verify, the same request with a tampered body and with a timestamp outside the tolerance must not.

Usage: receiver.py SECRET [--fail N] [--retry-after SECONDS] [--hold-first SECONDS]
Prints `listening PORT`, then one JSON line per request. The first N requests are answered 500 (with
Retry-After when given); with --hold-first the first request gets no answer for SECONDS (for a server
killed while it waits).
Binds 127.0.0.1 only.
"""

import argparse
import json
import sys
import threading
import time
from datetime import datetime, timezone
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

from standardwebhooks.webhooks import Webhook, WebhookVerificationError

ARGS = None
WEBHOOK = None
LOCK = threading.Lock()
COUNT = 0
# Standard Webhooks' tolerance is 5 minutes: 10 minutes back is well outside it.
STALE_SECONDS = 600


def rejection(body, headers):
    """The library's verdict on a request it must refuse: its error message, or "accepted"."""
    try:
        WEBHOOK.verify(body, headers)
        return "accepted"
    except WebhookVerificationError as e:
        return f"rejected: {e}"


def check(body, headers):
    record = {"verified": False, "error": None}
    try:
        record["payload"] = WEBHOOK.verify(body, headers)
        record["verified"] = True
    except WebhookVerificationError as e:
        record["error"] = str(e)
    tampered = body[:-1] + (b" " if body[-1:] != b" " else b"x")
    record["tampered"] = rejection(tampered, headers)
    stamp = int(headers.get("webhook-timestamp", "0") or 0)
    stale_at = datetime.fromtimestamp(stamp - STALE_SECONDS, tz=timezone.utc)
    stale = dict(headers)
    stale["webhook-timestamp"] = str(stamp - STALE_SECONDS)
    # Signed by the library itself for the stale time: only the timestamp can be what fails.
    stale["webhook-signature"] = WEBHOOK.sign(headers.get("webhook-id", ""), stale_at, body.decode())
    record["stale"] = rejection(body, stale)
    now = datetime.fromtimestamp(stamp, tz=timezone.utc)
    record["library_signature"] = WEBHOOK.sign(headers.get("webhook-id", ""), now, body.decode())
    return record


class Handler(BaseHTTPRequestHandler):
    def do_POST(self):
        global COUNT
        received = time.monotonic()
        body = self.rfile.read(int(self.headers.get("content-length", "0")))
        headers = {k.lower(): v for k, v in self.headers.items()}
        with LOCK:
            COUNT += 1
            n = COUNT
        record = {
            "n": n,
            "t": received,
            "path": self.path,
            "id": headers.get("webhook-id"),
            "timestamp": headers.get("webhook-timestamp"),
            "signature": headers.get("webhook-signature"),
            "content_type": headers.get("content-type"),
        }
        record.update(check(body, headers))
        print(json.dumps(record), flush=True)
        if ARGS.hold_first and n == 1:
            time.sleep(ARGS.hold_first)
        status = 500 if n <= ARGS.fail else 200
        try:
            self.send_response(status)
            if status == 500 and ARGS.retry_after:
                self.send_header("retry-after", str(ARGS.retry_after))
            self.send_header("content-length", "0")
            self.end_headers()
        except OSError:
            pass

    def log_message(self, *args):
        pass


def main():
    global ARGS, WEBHOOK
    p = argparse.ArgumentParser()
    p.add_argument("secret")
    p.add_argument("--fail", type=int, default=0)
    p.add_argument("--retry-after", type=int, default=0)
    p.add_argument("--hold-first", type=float, default=0)
    ARGS = p.parse_args()
    WEBHOOK = Webhook(ARGS.secret)
    server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    server.daemon_threads = True
    print(f"listening {server.server_address[1]}", flush=True)
    # Ends with the test that started it: stdin closes when the test drops its handle.
    threading.Thread(target=lambda: (sys.stdin.read(), server.shutdown()), daemon=True).start()
    server.serve_forever()


if __name__ == "__main__":
    main()
