# openapi-python-client settings for the generated test client (scripts/clients/run.sh).
# The generator reads only JSON, text and application/octet-stream responses; the artifact media types
# are binary, so they are read as octet-stream: the client then returns File (bytes) for them.
# Request bodies it sends only as application/octet-stream (which the server takes for a capture): it warns
# that it skips the other archive media types of POST /v1/captures, and that is expected.
project_name_override: recmv-client
package_name_override: recmv_client
content_type_overrides:
  model/gltf-binary: application/octet-stream
  model/obj: application/octet-stream
  application/yaml: text/plain
post_hooks: []
