openapi: 3.1.0
info:
  title: recmv reconstruction service
  version: 0.1.0
  summary: Dynamic 3D garments from a monocular video (REC-MV on CPUs), as jobs.
  description: |
    Upload a capture archive, create a job, follow its events, download the glTF.

    Errors are RFC 9457 problem details (`application/problem+json`) whose `type` is stable per kind
    of error (`/problems/<kind>`, relative to the server). When the server is configured with API keys,
    every `/v1` route needs `Authorization: Bearer KEY`; each key belongs to a tenant, and a tenant sees
    only its own captures and jobs (another tenant's id answers 404).

    Every response carries `x-request-id` (the client's, or one the server made).
  license:
    name: Apache-2.0
    identifier: Apache-2.0
servers:
  - url: http://127.0.0.1:8080
security:
  - bearer: []
tags:
  - name: captures
  - name: jobs
  - name: operations
  - name: dashboard
paths:
  /healthz:
    get:
      tags: [operations]
      operationId: healthz
      summary: Liveness.
      security: []
      responses:
        "200":
          description: The process serves requests.
          headers:
            x-request-id: { $ref: "#/components/headers/RequestId" }
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Status" }
  /readyz:
    get:
      tags: [operations]
      operationId: readyz
      summary: Readiness (the database answers).
      security: []
      responses:
        "200":
          description: Ready.
          headers:
            x-request-id: { $ref: "#/components/headers/RequestId" }
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Status" }
        "503": { $ref: "#/components/responses/Unavailable" }
  /metrics:
    get:
      tags: [operations]
      operationId: metrics
      summary: Prometheus metrics (queue depth, jobs by state, stage durations, HTTP latency).
      security: []
      responses:
        "200":
          description: Prometheus text exposition format 0.0.4.
          headers:
            x-request-id: { $ref: "#/components/headers/RequestId" }
          content:
            text/plain:
              schema: { type: string }
        "500": { $ref: "#/components/responses/Internal" }
  /openapi.yaml:
    get:
      tags: [operations]
      operationId: openapi
      summary: This document.
      security: []
      responses:
        "200":
          description: The OpenAPI document.
          headers:
            x-request-id: { $ref: "#/components/headers/RequestId" }
          content:
            application/yaml:
              schema: { type: object }
  /:
    get:
      tags: [dashboard]
      operationId: dashboard
      summary: The dashboard (HTML), which uses this API with the key a person enters.
      description: |
        A static page (job list, job pages with live progress and the 3D viewer, uploads); it and its
        files under `/dashboard/` hold no tenant's data and need no key. Each answer has a strong ETag
        (the file's sha256, revalidated with `Cache-Control: no-cache`) and a Content-Security-Policy
        that allows nothing from other origins.
      security: []
      parameters:
        - { $ref: "#/components/parameters/IfNoneMatch" }
      responses:
        "200":
          description: The page.
          headers:
            ETag: { $ref: "#/components/headers/ETag" }
            Content-Security-Policy: { $ref: "#/components/headers/ContentSecurityPolicy" }
            x-request-id: { $ref: "#/components/headers/RequestId" }
          content:
            text/html:
              schema: { type: string }
        "304": { $ref: "#/components/responses/NotModified" }
  /dashboard/{name}:
    get:
      tags: [dashboard]
      operationId: dashboardFile
      summary: One of the dashboard's scripts, styles or vendored files (three.js and its licence).
      security: []
      parameters:
        - name: name
          in: path
          required: true
          description: "A file the page loads, e.g. `app.js` or `vendor/three.min.js`; it may contain `/`."
          schema: { type: string, minLength: 1 }
        - { $ref: "#/components/parameters/IfNoneMatch" }
      responses:
        "200":
          description: The file, with its own media type.
          headers:
            ETag: { $ref: "#/components/headers/ETag" }
            Content-Security-Policy: { $ref: "#/components/headers/ContentSecurityPolicy" }
            x-request-id: { $ref: "#/components/headers/RequestId" }
          content:
            text/javascript:
              schema: { type: string }
            text/css:
              schema: { type: string }
            text/html:
              schema: { type: string }
            text/plain:
              schema: { type: string }
            image/svg+xml:
              schema: { type: string }
        "304": { $ref: "#/components/responses/NotModified" }
        "404": { $ref: "#/components/responses/NotFound" }
  /v1/captures:
    post:
      tags: [captures]
      operationId: createCapture
      summary: Upload a capture archive (zip or tar.gz).
      description: |
        The body is the archive itself (not multipart). It is streamed to disk, validated, and kept under
        its content hash: the same bytes always answer the same capture id (200 when it already exists).
        Bodies over the server's upload limit answer 413.

        A capture valid in form is then checked for sense, and refused with 422 `capture-implausible`
        (each problem naming its file and field, e.g. `capture.json: frames[12].pose[3]`) when:

        - a shape coefficient is outside [-5, 5] (`body.betas[i]`; `shape[i]` in smpl_rec.npz);
        - a focal length gives a field of view outside [1°, 160°] across its image axis, i.e.
          `2·atan(width / (2·fx))` (and the same for `fy` with the height), or fx / fy is beyond 2:1;
        - the principal point is more than half an image outside the image (`cx` outside
          [-0.5·width, 1.5·width], `cy` likewise with the height);
        - a joint's axis-angle is not finite or longer than one turn (2π rad; degrees instead of radians);
        - a frame's posed body is behind the camera (pelvis depth ≤ 0) or projects entirely outside the
          image (`frames[i].trans`);
        - the posed body disagrees with the person's mask (parsing label > 0; skirt, dress and coat pixels
          only where the body is, since they hang clear of it), silhouette IoU under 0.6, in more than half
          of the frames. The problem then also carries a `diagnosis` of the likely cause:
          `flipped_camera_convention` (OpenGL's y up, z backward where OpenCV's y down, z forward is
          expected), `upside_down` (a y-up root orientation in a y-down camera) or `other_poses` (the
          parameters of another person or another video), and the `body_agreement` measured.

        An accepted capture's summary reports `body_agreement`: per frame the IoU and the offset between
        the body's and the person's centroids, and the frames under the threshold.
      requestBody:
        required: true
        description: |
          The archive's bytes. Any of these media types is accepted; the format is read from the content.
        content:
          application/zip:
            schema: { $ref: "#/components/schemas/Archive" }
          application/gzip:
            schema: { $ref: "#/components/schemas/Archive" }
          application/x-gzip:
            schema: { $ref: "#/components/schemas/Archive" }
          application/x-zip-compressed:
            schema: { $ref: "#/components/schemas/Archive" }
          application/x-tar+gzip:
            schema: { $ref: "#/components/schemas/Archive" }
          application/octet-stream:
            schema: { $ref: "#/components/schemas/Archive" }
      responses:
        "200":
          description: The same content was uploaded before; its capture.
          headers:
            Location: { $ref: "#/components/headers/CaptureLocation" }
            x-request-id: { $ref: "#/components/headers/RequestId" }
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Capture" }
        "201":
          description: Accepted and validated.
          headers:
            Location: { $ref: "#/components/headers/CaptureLocation" }
            x-request-id: { $ref: "#/components/headers/RequestId" }
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Capture" }
        "400": { $ref: "#/components/responses/BadRequest" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "429": { $ref: "#/components/responses/TooManyRequests" }
        "413": { $ref: "#/components/responses/TooLarge" }
        "415": { $ref: "#/components/responses/UnsupportedMediaType" }
        "422": { $ref: "#/components/responses/Unprocessable" }
        "500": { $ref: "#/components/responses/Internal" }
        "503": { $ref: "#/components/responses/Unavailable" }
  /v1/captures/{capture_id}:
    parameters:
      - { $ref: "#/components/parameters/CaptureId" }
    get:
      tags: [captures]
      operationId: getCapture
      summary: A capture and its summary.
      responses:
        "200":
          description: The capture.
          headers:
            x-request-id: { $ref: "#/components/headers/RequestId" }
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Capture" }
        "400": { $ref: "#/components/responses/BadRequest" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "429": { $ref: "#/components/responses/TooManyRequests" }
        "404": { $ref: "#/components/responses/NotFound" }
        "500": { $ref: "#/components/responses/Internal" }
        "503": { $ref: "#/components/responses/Unavailable" }
    delete:
      tags: [captures]
      operationId: deleteCapture
      summary: Remove the capture, its finished jobs and their artifacts.
      description: |
        Refused with 409 while a queued or running job uses the capture (cancel it or let it finish).
        The capture's finished jobs are deleted with it, events and artifacts included. The stored bytes
        are freed once no capture of any tenant has the same content. A capture that no job uses also
        expires on its own, as long after its upload as finished jobs are kept (`--artifact-retention-secs`).
      responses:
        "204":
          description: Deleted.
          headers:
            x-request-id: { $ref: "#/components/headers/RequestId" }
        "400": { $ref: "#/components/responses/BadRequest" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "429": { $ref: "#/components/responses/TooManyRequests" }
        "404": { $ref: "#/components/responses/NotFound" }
        "409":
          description: "`capture-in-use`: a queued or running job uses the capture."
          headers:
            x-request-id: { $ref: "#/components/headers/RequestId" }
          content:
            application/problem+json:
              schema: { $ref: "#/components/schemas/Problem" }
        "500": { $ref: "#/components/responses/Internal" }
        "503": { $ref: "#/components/responses/Unavailable" }
  /v1/captures/{capture_id}/preview.png:
    parameters:
      - { $ref: "#/components/parameters/CaptureId" }
    get:
      tags: [captures]
      operationId: capturePreview
      summary: A contact sheet of the capture, to see whether the SMPL parameters fit.
      description: |
        Up to six frames, evenly spaced, in rows of three (each scaled to at most 256 px a side): the
        parsing labels coloured over the frame, and the posed body's outline (white, edged in black)
        drawn over them.
      responses:
        "200":
          description: The contact sheet.
          headers:
            x-request-id: { $ref: "#/components/headers/RequestId" }
          content:
            image/png:
              schema: { $ref: "#/components/schemas/Binary" }
        "400": { $ref: "#/components/responses/BadRequest" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "429": { $ref: "#/components/responses/TooManyRequests" }
        "404": { $ref: "#/components/responses/NotFound" }
        "500": { $ref: "#/components/responses/Internal" }
        "503": { $ref: "#/components/responses/Unavailable" }
  /v1/jobs:
    post:
      tags: [jobs]
      operationId: createJob
      summary: Queue a reconstruction job.
      description: |
        With an `Idempotency-Key`, the same key and body answer the same job (with
        `Idempotent-Replayed: true`); the same key with another body answers 422.

        With a `webhook`, the job's events named in `webhook_events` (default `terminal`) are POSTed to
        it (see the callback `jobEvent`), signed as Standard Webhooks says with the tenant's secret. The URL
        must be https, and the server refuses one whose host is (or, when each attempt resolves it,
        resolves to) a private, loopback or link-local address, unless started with `--webhook-allow`
        naming the network; http is accepted only to loopback hosts, and only when the server is started
        with `--webhook-allow-http` (for tests). A refused URL answers 422 `invalid-request` naming the
        field; a name that resolves to a refused address fails its deliveries (see the deliveries).
      parameters:
        - name: Idempotency-Key
          in: header
          required: false
          description: A unique key per intended job (a UUID is a good one), 1-255 characters.
          schema: { type: string, minLength: 1, maxLength: 255 }
      requestBody:
        required: true
        content:
          application/json:
            schema: { $ref: "#/components/schemas/CreateJob" }
      responses:
        "202":
          description: Queued (or the job the Idempotency-Key created before).
          headers:
            Location: { $ref: "#/components/headers/JobLocation" }
            Idempotent-Replayed:
              description: "`true` when this answers an earlier request with the same key."
              schema: { type: string, enum: ["true"] }
            x-request-id: { $ref: "#/components/headers/RequestId" }
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Job" }
        "400": { $ref: "#/components/responses/BadRequest" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "429": { $ref: "#/components/responses/TooManyRequests" }
        "413": { $ref: "#/components/responses/TooLarge" }
        "415": { $ref: "#/components/responses/UnsupportedMediaType" }
        "422": { $ref: "#/components/responses/Unprocessable" }
        "500": { $ref: "#/components/responses/Internal" }
        "503": { $ref: "#/components/responses/Unavailable" }
      callbacks:
        jobEvent:
          "{$request.body#/webhook}":
            post:
              summary: One of the job's events, as its webhook asked for.
              description: |
                The body is the event as the event stream carries it (an `Event`) with the job as
                `GET /v1/jobs/{job_id}` shows it under `job` (as it was when the delivery was first sent).
                Every event the webhook names gets one delivery (`progress` at most every
                `--webhook-progress-secs`, 5 s by default); a job's deliveries are sent one at a time, in
                event order (one waiting for a retry holds back the job's later ones). The signature is Standard Webhooks': base64 of
                HMAC-SHA256, keyed with the base64-decoded part of the tenant's secret after `whsec_`, over
                `webhook-id.webhook-timestamp.body`; verify it (and that the timestamp is within 5 minutes)
                before trusting the body. Any 2xx answer delivers it. Network errors, timeouts, 408, 429
                and 5xx are retried with exponential backoff and jitter (at least `Retry-After`), up to
                `--webhook-max-attempts` (8) attempts, under the same `webhook-id`: deduplicate on it.
                Other answers (redirects are not followed) fail the delivery at once. At most 4 KiB of an
                answer's body is read.
              parameters:
                - name: webhook-id
                  in: header
                  required: true
                  description: The delivery's id (`msg_` and 32 hex digits), the same on every attempt.
                  schema: { type: string }
                - name: webhook-timestamp
                  in: header
                  required: true
                  description: The attempt's time, seconds since the Unix epoch.
                  schema: { type: string, pattern: "^[0-9]+$" }
                - name: webhook-signature
                  in: header
                  required: true
                  description: "`v1,` and the base64 signature."
                  schema: { type: string }
              requestBody:
                required: true
                content:
                  application/json:
                    schema: { $ref: "#/components/schemas/WebhookPayload" }
              responses:
                "2XX":
                  description: Delivered.
                default:
                  description: Not delivered; retried for network errors, 408, 429 and 5xx.
    get:
      tags: [jobs]
      operationId: listJobs
      summary: The tenant's jobs, newest first.
      parameters:
        - name: status
          in: query
          required: false
          schema: { $ref: "#/components/schemas/JobStatus" }
        - name: limit
          in: query
          required: false
          schema: { type: integer, minimum: 1, maximum: 100, default: 20 }
        - name: cursor
          in: query
          required: false
          description: "`next_cursor` of the previous page."
          schema: { type: string, pattern: "^[1-9][0-9]{0,17}$" }
      responses:
        "200":
          description: One page.
          headers:
            x-request-id: { $ref: "#/components/headers/RequestId" }
          content:
            application/json:
              schema: { $ref: "#/components/schemas/JobPage" }
        "400": { $ref: "#/components/responses/BadRequest" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "429": { $ref: "#/components/responses/TooManyRequests" }
        "500": { $ref: "#/components/responses/Internal" }
        "503": { $ref: "#/components/responses/Unavailable" }
  /v1/jobs/{job_id}:
    parameters:
      - { $ref: "#/components/parameters/JobId" }
    get:
      tags: [jobs]
      operationId: getJob
      summary: Status, stage, progress, queue position, ETA, stage times, error, artifacts.
      responses:
        "200":
          description: The job.
          headers:
            x-request-id: { $ref: "#/components/headers/RequestId" }
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Job" }
        "400": { $ref: "#/components/responses/BadRequest" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "429": { $ref: "#/components/responses/TooManyRequests" }
        "404": { $ref: "#/components/responses/NotFound" }
        "500": { $ref: "#/components/responses/Internal" }
        "503": { $ref: "#/components/responses/Unavailable" }
    delete:
      tags: [jobs]
      operationId: deleteJob
      summary: Remove the job, its events and its artifacts (a running job is stopped first).
      responses:
        "204":
          description: Deleted.
          headers:
            x-request-id: { $ref: "#/components/headers/RequestId" }
        "400": { $ref: "#/components/responses/BadRequest" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "429": { $ref: "#/components/responses/TooManyRequests" }
        "404": { $ref: "#/components/responses/NotFound" }
        "500": { $ref: "#/components/responses/Internal" }
        "503": { $ref: "#/components/responses/Unavailable" }
  /v1/jobs/{job_id}/cancel:
    parameters:
      - { $ref: "#/components/parameters/JobId" }
    post:
      tags: [jobs]
      operationId: cancelJob
      summary: Cancel a queued or running job.
      description: A queued job is cancelled at once; a running one stops within a second.
      responses:
        "202":
          description: Cancelled, or cancellation requested (the job's status turns `cancelled`).
          headers:
            x-request-id: { $ref: "#/components/headers/RequestId" }
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Job" }
        "400": { $ref: "#/components/responses/BadRequest" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "429": { $ref: "#/components/responses/TooManyRequests" }
        "404": { $ref: "#/components/responses/NotFound" }
        "409": { $ref: "#/components/responses/Conflict" }
        "500": { $ref: "#/components/responses/Internal" }
        "503": { $ref: "#/components/responses/Unavailable" }
  /v1/jobs/{job_id}/events:
    parameters:
      - { $ref: "#/components/parameters/JobId" }
    get:
      tags: [jobs]
      operationId: jobEvents
      summary: The job's events as Server-Sent Events.
      description: |
        Every event has an `id:` (increasing), an `event:` name (`queued`, `started`, `stage_started`,
        `stage_finished`, `progress`, `warning`, `artifact`, `retry`, `terminal`) and JSON `data:`
        (an `Event`). Events are persisted: reconnecting with `Last-Event-ID` replays what was missed,
        also across server restarts. Comments keep the connection alive. The `terminal` event ends the
        stream.
      parameters:
        - name: Last-Event-ID
          in: header
          required: false
          schema: { type: string, pattern: "^[0-9]{1,18}$" }
        - name: last_event_id
          in: query
          required: false
          description: The same as Last-Event-ID, for clients that cannot set headers.
          schema: { type: string, pattern: "^[0-9]{1,18}$" }
      responses:
        "200":
          description: The event stream.
          headers:
            x-request-id: { $ref: "#/components/headers/RequestId" }
          content:
            text/event-stream:
              schema: { type: string }
              itemSchema: { $ref: "#/components/schemas/Event" }
        "400": { $ref: "#/components/responses/BadRequest" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "429": { $ref: "#/components/responses/TooManyRequests" }
        "404": { $ref: "#/components/responses/NotFound" }
        "500": { $ref: "#/components/responses/Internal" }
        "503": { $ref: "#/components/responses/Unavailable" }
  /v1/jobs/{job_id}/deliveries:
    parameters:
      - { $ref: "#/components/parameters/JobId" }
    get:
      tags: [jobs]
      operationId: jobDeliveries
      summary: The job's webhook deliveries, in event order, with every attempt's status code and times.
      parameters:
        - name: after
          in: query
          required: false
          description: "`next_cursor` of the previous page (an event id)."
          schema: { type: string, pattern: "^[0-9]{1,18}$" }
        - name: limit
          in: query
          required: false
          schema: { type: integer, minimum: 1, maximum: 100, default: 100 }
      responses:
        "200":
          description: One page.
          headers:
            x-request-id: { $ref: "#/components/headers/RequestId" }
          content:
            application/json:
              schema: { $ref: "#/components/schemas/DeliveryPage" }
        "400": { $ref: "#/components/responses/BadRequest" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "429": { $ref: "#/components/responses/TooManyRequests" }
        "404": { $ref: "#/components/responses/NotFound" }
        "500": { $ref: "#/components/responses/Internal" }
        "503": { $ref: "#/components/responses/Unavailable" }
  /v1/jobs/{job_id}/result.glb:
    parameters:
      - { $ref: "#/components/parameters/JobId" }
    get:
      tags: [jobs]
      operationId: jobResult
      summary: All garments, animated, as binary glTF.
      parameters:
        - { $ref: "#/components/parameters/Range" }
        - { $ref: "#/components/parameters/IfNoneMatch" }
        - { $ref: "#/components/parameters/IfRange" }
      responses:
        "200": { $ref: "#/components/responses/Glb" }
        "206": { $ref: "#/components/responses/GlbPart" }
        "304": { $ref: "#/components/responses/NotModified" }
        "400": { $ref: "#/components/responses/BadRequest" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "429": { $ref: "#/components/responses/TooManyRequests" }
        "404": { $ref: "#/components/responses/NotFound" }
        "409": { $ref: "#/components/responses/Conflict" }
        "416": { $ref: "#/components/responses/RangeNotSatisfiable" }
        "500": { $ref: "#/components/responses/Internal" }
        "503": { $ref: "#/components/responses/Unavailable" }
  /v1/jobs/{job_id}/artifacts/{name}:
    parameters:
      - { $ref: "#/components/parameters/JobId" }
      - name: name
        in: path
        required: true
        description: "An artifact name from the job's `artifacts`; it may contain `/` (canonical/skirt.obj)."
        schema: { type: string, minLength: 1 }
    get:
      tags: [jobs]
      operationId: jobArtifact
      summary: "One artifact: result.glb, <garment>.glb, canonical/<garment>.obj, meshes.zip, report.json."
      parameters:
        - { $ref: "#/components/parameters/Range" }
        - { $ref: "#/components/parameters/IfNoneMatch" }
        - { $ref: "#/components/parameters/IfRange" }
      responses:
        "200": { $ref: "#/components/responses/Artifact" }
        "206": { $ref: "#/components/responses/ArtifactPart" }
        "304": { $ref: "#/components/responses/NotModified" }
        "400": { $ref: "#/components/responses/BadRequest" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "429": { $ref: "#/components/responses/TooManyRequests" }
        "404": { $ref: "#/components/responses/NotFound" }
        "409": { $ref: "#/components/responses/Conflict" }
        "416": { $ref: "#/components/responses/RangeNotSatisfiable" }
        "500": { $ref: "#/components/responses/Internal" }
        "503": { $ref: "#/components/responses/Unavailable" }
components:
  securitySchemes:
    bearer:
      type: http
      scheme: bearer
      description: An API key from the server's key file (only when the server has one).
  headers:
    RequestId:
      description: The request's id, also on every log line about it.
      schema: { type: string }
    JobLocation:
      description: The job's URL.
      schema: { type: string }
    CaptureLocation:
      description: The capture's URL.
      schema: { type: string }
    ETag:
      description: The content's sha256, quoted (strong).
      schema: { type: string }
    AcceptRanges:
      schema: { type: string, enum: [bytes] }
    ContentLength:
      schema: { type: integer, minimum: 0 }
    ContentRange:
      description: "`bytes START-END/LENGTH`."
      schema: { type: string }
    ContentSecurityPolicy:
      description: "`default-src 'self'` and stricter: nothing from other origins, no plugins, no framing."
      schema: { type: string }
    ContentDisposition:
      description: "`attachment; filename=\"NAME\"` with the artifact's file name."
      schema: { type: string }
  parameters:
    JobId:
      name: job_id
      in: path
      required: true
      schema: { type: string, minLength: 1 }
    CaptureId:
      name: capture_id
      in: path
      required: true
      schema: { type: string, minLength: 1 }
    Range:
      name: Range
      in: header
      required: false
      description: One byte range, e.g. `bytes=0-1023`, `bytes=1024-` or `bytes=-16`.
      schema: { type: string }
    IfNoneMatch:
      name: If-None-Match
      in: header
      required: false
      schema: { type: string }
    IfRange:
      name: If-Range
      in: header
      required: false
      schema: { type: string }
  responses:
    Glb:
      description: The whole binary glTF.
      headers:
        ETag: { $ref: "#/components/headers/ETag" }
        Accept-Ranges: { $ref: "#/components/headers/AcceptRanges" }
        Content-Length: { $ref: "#/components/headers/ContentLength" }
        Content-Disposition: { $ref: "#/components/headers/ContentDisposition" }
        x-request-id: { $ref: "#/components/headers/RequestId" }
      content:
        model/gltf-binary:
          schema: { $ref: "#/components/schemas/Binary" }
    GlbPart:
      description: One byte range of the binary glTF.
      headers:
        ETag: { $ref: "#/components/headers/ETag" }
        Content-Range: { $ref: "#/components/headers/ContentRange" }
        Content-Length: { $ref: "#/components/headers/ContentLength" }
        x-request-id: { $ref: "#/components/headers/RequestId" }
      content:
        model/gltf-binary:
          schema: { $ref: "#/components/schemas/Binary" }
    Artifact:
      description: |
        The whole artifact, with its own media type: model/gltf-binary (`*.glb`), model/obj (`*.obj`),
        application/zip (`*.zip`), application/json (`*.json`), application/octet-stream (anything else).
        The bytes are the file as written; clients should read them as bytes, whatever the type.
      headers:
        ETag: { $ref: "#/components/headers/ETag" }
        Accept-Ranges: { $ref: "#/components/headers/AcceptRanges" }
        Content-Length: { $ref: "#/components/headers/ContentLength" }
        Content-Disposition: { $ref: "#/components/headers/ContentDisposition" }
        x-request-id: { $ref: "#/components/headers/RequestId" }
      content:
        model/gltf-binary:
          schema: { $ref: "#/components/schemas/Binary" }
        model/obj:
          schema: { $ref: "#/components/schemas/Binary" }
        application/zip:
          schema: { $ref: "#/components/schemas/Binary" }
        application/octet-stream:
          schema: { $ref: "#/components/schemas/Binary" }
        application/json:
          schema: { type: object, description: "report.json, curves.json: the file's JSON document." }
    ArtifactPart:
      description: One byte range of the artifact (bytes, whatever its media type).
      headers:
        ETag: { $ref: "#/components/headers/ETag" }
        Content-Range: { $ref: "#/components/headers/ContentRange" }
        Content-Length: { $ref: "#/components/headers/ContentLength" }
        x-request-id: { $ref: "#/components/headers/RequestId" }
      content:
        model/gltf-binary:
          schema: { $ref: "#/components/schemas/Binary" }
        model/obj:
          schema: { $ref: "#/components/schemas/Binary" }
        application/zip:
          schema: { $ref: "#/components/schemas/Binary" }
        application/octet-stream:
          schema: { $ref: "#/components/schemas/Binary" }
        application/json:
          schema: { $ref: "#/components/schemas/Binary" }
    NotModified:
      description: The client's copy (If-None-Match) is current.
      headers:
        ETag: { schema: { type: string } }
        x-request-id: { $ref: "#/components/headers/RequestId" }
    BadRequest:
      description: "Malformed request: `malformed-json`, `bad-request`."
      headers:
        x-request-id: { $ref: "#/components/headers/RequestId" }
      content:
        application/problem+json:
          schema: { $ref: "#/components/schemas/Problem" }
    Unauthorized:
      description: "`unauthorized`: missing or unknown API key."
      headers:
        WWW-Authenticate: { schema: { type: string } }
        x-request-id: { $ref: "#/components/headers/RequestId" }
      content:
        application/problem+json:
          schema: { $ref: "#/components/schemas/Problem" }
    NotFound:
      description: "`not-found`, or `route-not-found`."
      headers:
        x-request-id: { $ref: "#/components/headers/RequestId" }
      content:
        application/problem+json:
          schema: { $ref: "#/components/schemas/Problem" }
    Conflict:
      description: "`job-finished` (nothing to cancel) or `artifact-not-ready`."
      headers:
        x-request-id: { $ref: "#/components/headers/RequestId" }
      content:
        application/problem+json:
          schema: { $ref: "#/components/schemas/Problem" }
    TooLarge:
      description: "`payload-too-large` (the body), `capture-too-large` or `capture-too-many-entries` (unpacked)."
      headers:
        x-request-id: { $ref: "#/components/headers/RequestId" }
      content:
        application/problem+json:
          schema: { $ref: "#/components/schemas/Problem" }
    UnsupportedMediaType:
      description: "`unsupported-media-type`."
      headers:
        x-request-id: { $ref: "#/components/headers/RequestId" }
      content:
        application/problem+json:
          schema: { $ref: "#/components/schemas/Problem" }
    Unprocessable:
      description: |
        `invalid-request`, `unknown-capture`, `idempotency-key-reused`, `capture-invalid` (with
        `problems`), `capture-unreadable-archive`, `capture-unsafe-entry` (with `entry`),
        `capture-implausible` (with `problems`, and `diagnosis` and `body_agreement` when the body was posed).
      headers:
        x-request-id: { $ref: "#/components/headers/RequestId" }
      content:
        application/problem+json:
          schema: { $ref: "#/components/schemas/Problem" }
    RangeNotSatisfiable:
      description: "`range-not-satisfiable`."
      headers:
        Content-Range: { schema: { type: string } }
        x-request-id: { $ref: "#/components/headers/RequestId" }
      content:
        application/problem+json:
          schema: { $ref: "#/components/schemas/Problem" }
    Internal:
      description: "`internal` (logged; no details), `capture-io`, `capture-write`."
      headers:
        x-request-id: { $ref: "#/components/headers/RequestId" }
      content:
        application/problem+json:
          schema: { $ref: "#/components/schemas/Problem" }
    TooManyRequests:
      description: |
        `rate-limited`: the API key's tenant is over the server's request rate (`--rate-limit-per-second`,
        `--rate-limit-burst`; unlimited unless set). Any `/v1` route may answer it; retry after
        `Retry-After` seconds.
      headers:
        Retry-After:
          description: Whole seconds, at least 1, until the tenant may send again.
          schema: { type: integer, minimum: 1 }
        x-request-id: { $ref: "#/components/headers/RequestId" }
      content:
        application/problem+json:
          schema: { $ref: "#/components/schemas/Problem" }
    Unavailable:
      description: "`overloaded`, `timeout`, `not-ready`; retry after `Retry-After` seconds."
      headers:
        Retry-After: { schema: { type: string } }
        x-request-id: { $ref: "#/components/headers/RequestId" }
      content:
        application/problem+json:
          schema: { $ref: "#/components/schemas/Problem" }
  schemas:
    Archive:
      type: string
      format: binary
      description: A capture archive (zip, or gzip-compressed tar), as raw bytes.
    Binary:
      type: string
      format: binary
      description: Raw bytes.
    Status:
      type: object
      required: [status]
      properties:
        status: { type: string }
    Problem:
      type: object
      description: RFC 9457 problem details.
      required: [type, title, status, detail]
      properties:
        type: { type: string, description: "Stable per kind: /problems/<kind>." }
        title: { type: string }
        status: { type: integer, minimum: 100, maximum: 599 }
        detail: { type: string }
        problems:
          type: array
          description: Every problem found in a capture (capture-invalid).
          items:
            type: object
            required: [file, field, message]
            properties:
              file: { type: string }
              field: { type: [string, "null"] }
              message: { type: string }
        entry: { type: string, description: The refused archive entry (capture-unsafe-entry). }
        diagnosis:
          type: object
          description: The likely cause when most frames disagree (capture-implausible).
          required: [kind, message]
          properties:
            kind: { type: string, enum: [flipped_camera_convention, upside_down, other_poses] }
            message: { type: string }
        body_agreement: { $ref: "#/components/schemas/BodyAgreement" }
        limit: { type: integer, description: The limit in bytes that was exceeded. }
    GarmentType:
      type: string
      enum: [short_sleeve_upper, long_sleeve_upper, no_sleeve_upper, tube, dress, skirt, long_pants, short_pants, coat]
    Preset:
      type: string
      enum: [preview, standard, high]
    JobStatus:
      type: string
      enum: [queued, running, succeeded, failed, cancelled]
    Capture:
      type: object
      required: [id, sha256, bytes, format, created_at, summary]
      properties:
        id: { type: string }
        sha256: { type: string, pattern: "^[0-9a-f]{64}$" }
        bytes: { type: integer, minimum: 0 }
        format: { type: string, enum: [zip, tar.gz] }
        created_at: { type: string, format: date-time }
        summary: { $ref: "#/components/schemas/CaptureSummary" }
    CaptureSummary:
      type: object
      required: [format, frames, image_size, fps, scheme, body_model, garments, frames_with_mask,
                 frames_with_curve_labels, labels, suggested_garments]
      properties:
        format: { type: string, enum: [bundle, rec_mv] }
        frames: { type: integer, minimum: 1 }
        image_size:
          type: array
          description: "[width, height] in pixels."
          items: { type: integer }
          minItems: 2
          maxItems: 2
        fps: { type: number }
        scheme: { type: string }
        body_model: { type: string }
        garments:
          type: array
          items: { $ref: "#/components/schemas/GarmentType" }
        frames_with_mask: { type: integer }
        frames_with_curve_labels: { type: integer }
        labels:
          type: array
          items:
            type: object
            required: [label, name, pixel_fraction, person_fraction, frames]
            properties:
              label: { type: integer }
              name: { type: string }
              pixel_fraction: { type: number }
              person_fraction: { type: number }
              frames: { type: integer }
        suggested_garments:
          type: array
          items:
            type: object
            required: [garment, evidence]
            properties:
              garment: { $ref: "#/components/schemas/GarmentType" }
              evidence: { type: string }
        body_agreement:
          description: |
            The posed body against the person's mask (absent from captures stored before the check).
          oneOf:
            - { $ref: "#/components/schemas/BodyAgreement" }
            - { type: "null" }
    BodyAgreement:
      type: object
      required: [min_frame_iou, mean_iou, frames, disagreeing_frames, diagnosis]
      properties:
        min_frame_iou: { type: number, description: A frame disagrees under this IoU. }
        mean_iou: { type: number }
        frames:
          type: array
          items:
            type: object
            required: [frame, iou, offset, offset_px, body_pixels, person_pixels]
            properties:
              frame: { type: integer, minimum: 0 }
              iou: { type: number, minimum: 0, maximum: 1 }
              offset:
                description: Body centroid minus person centroid, [dx, dy] in pixels; null when either is empty.
                oneOf:
                  - { type: array, items: { type: number }, minItems: 2, maxItems: 2 }
                  - { type: "null" }
              offset_px: { type: [number, "null"], description: The offset's length in pixels. }
              body_pixels: { type: integer, minimum: 0 }
              person_pixels: { type: integer, minimum: 0 }
        disagreeing_frames:
          type: array
          items: { type: integer, minimum: 0 }
        diagnosis:
          oneOf:
            - type: object
              required: [kind]
              properties:
                kind: { type: string, enum: [flipped_camera_convention, upside_down, other_poses] }
            - { type: "null" }
    CreateJob:
      type: object
      additionalProperties: false
      required: [capture_id]
      properties:
        capture_id: { type: string }
        garments:
          type: array
          description: Garments to reconstruct; empty means the capture's own list.
          items: { $ref: "#/components/schemas/GarmentType" }
        preset: { $ref: "#/components/schemas/Preset" }
        threads:
          type: [integer, "null"]
          minimum: 1
          description: The job's thread budget (its own pool), at most the server's total.
        options:
          type: object
          additionalProperties: false
          properties:
            max_attempts: { type: [integer, "null"], minimum: 1, maximum: 10 }
            include_body:
              type: boolean
              default: false
              description: "`result.glb` also carries the posed body as its own animated node, `body`."
        webhook:
          type: [string, "null"]
          maxLength: 2048
          pattern: "^https?://"
          description: |
            Where the job's events are POSTed (see the `jobEvent` callback): an https URL whose host is a
            public address, unless the server allows otherwise.
        webhook_events:
          type: [array, "null"]
          minItems: 1
          description: The events delivered to `webhook` (it must be set); `[terminal]` when absent.
          items: { $ref: "#/components/schemas/WebhookEvent" }
    WebhookEvent:
      type: string
      enum: [started, stage_finished, progress, artifact, terminal]
    Job:
      type: object
      required: [id, capture_id, status, garments, preset, threads, options, webhook, webhook_events, stage,
                 progress, queue_position, eta_seconds, stages, attempt, max_attempts, error, created_at,
                 started_at, finished_at, updated_at, artifacts, links]
      properties:
        id: { type: string }
        capture_id: { type: string }
        status: { $ref: "#/components/schemas/JobStatus" }
        garments:
          type: array
          items: { $ref: "#/components/schemas/GarmentType" }
        preset: { $ref: "#/components/schemas/Preset" }
        threads: { type: integer, minimum: 1 }
        options: { type: object }
        webhook: { type: [string, "null"], description: The job's webhook URL. }
        webhook_events:
          type: array
          description: The events delivered to the webhook (empty without one).
          items: { $ref: "#/components/schemas/WebhookEvent" }
        stage: { type: [string, "null"], description: The current (or last) stage. }
        progress: { type: number, minimum: 0, maximum: 1 }
        queue_position: { type: [integer, "null"], minimum: 1, description: While queued; 1 runs next. }
        eta_seconds: { type: [number, "null"], description: While running. }
        stages:
          type: array
          description: Finished stages of the current attempt with their wall time.
          items:
            type: object
            required: [stage, seconds]
            properties:
              stage: { type: string }
              seconds: { type: number }
        attempt: { type: integer, minimum: 0 }
        max_attempts: { type: integer, minimum: 1 }
        error:
          description: The last attempt's error (a problem object) when failed or retrying.
          oneOf:
            - { type: "null" }
            - { $ref: "#/components/schemas/Problem" }
        created_at: { type: string, format: date-time }
        started_at: { type: [string, "null"], format: date-time }
        finished_at: { type: [string, "null"], format: date-time }
        updated_at: { type: string, format: date-time }
        artifacts:
          type: array
          items: { $ref: "#/components/schemas/ArtifactRef" }
        links:
          type: object
          required: [self, events, cancel, result]
          properties:
            self: { type: string }
            events: { type: string }
            cancel: { type: string }
            result: { type: [string, "null"] }
            deliveries: { type: string }
    ArtifactRef:
      type: object
      required: [name, bytes, content_type, sha256, url]
      properties:
        name: { type: string }
        bytes: { type: integer }
        content_type: { type: string }
        sha256: { type: string }
        url: { type: string }
    JobPage:
      type: object
      required: [jobs, next_cursor]
      properties:
        jobs:
          type: array
          items: { $ref: "#/components/schemas/Job" }
        next_cursor: { type: [string, "null"] }
    Event:
      type: object
      required: [id, job_id, attempt, kind, data, created_at]
      properties:
        id: { type: integer }
        job_id: { type: string }
        attempt: { type: integer }
        kind:
          type: string
          enum: [queued, started, stage_started, stage_finished, progress, warning, artifact, retry, terminal]
        data:
          type: object
          description: |
            started {attempt, threads, worker (the host's lease owner name)};
            stage_started {stage, progress}; stage_finished {stage, seconds, progress};
            progress {stage, fraction, progress, losses: {name: value}}; warning {message};
            artifact {name, bytes, content_type, url}; retry {message, attempt, error};
            terminal {status, error?}.
        created_at: { type: string, format: date-time }
    WebhookPayload:
      description: The event as the event stream carries it, and the job.
      allOf:
        - { $ref: "#/components/schemas/Event" }
        - type: object
          required: [job]
          properties:
            job: { $ref: "#/components/schemas/Job" }
    DeliveryAttempt:
      type: object
      required: [attempt, started_at, finished_at, status_code, error]
      properties:
        attempt: { type: integer, minimum: 1 }
        started_at: { type: string, format: date-time }
        finished_at:
          type: [string, "null"]
          format: date-time
          description: Null while in flight, or when the server stopped during the attempt.
        status_code:
          type: [integer, "null"]
          description: The receiver's HTTP status; null when none came (network error, timeout, refused).
        error: { type: [string, "null"], description: Why the attempt did not deliver. }
    Delivery:
      type: object
      required: [id, event_id, kind, url, status, next_attempt_at, attempts, created_at, updated_at]
      properties:
        id: { type: string, description: "The `webhook-id` header of every attempt." }
        event_id: { type: integer, description: The event it carries (its SSE id). }
        kind: { $ref: "#/components/schemas/WebhookEvent" }
        url: { type: string }
        status: { type: string, enum: [pending, delivered, failed] }
        next_attempt_at:
          type: [string, "null"]
          format: date-time
          description: While pending, when it is (re)tried.
        attempts:
          type: array
          items: { $ref: "#/components/schemas/DeliveryAttempt" }
        created_at: { type: string, format: date-time }
        updated_at: { type: string, format: date-time }
    DeliveryPage:
      type: object
      required: [deliveries, next_cursor]
      properties:
        deliveries:
          type: array
          items: { $ref: "#/components/schemas/Delivery" }
        next_cursor: { type: [string, "null"] }
