// Generates the TypeScript types of openapi/openapi.yaml with openapi-typescript, binary bodies as Blob.
// Usage: node scripts/clients/gen-ts.mjs SPEC OUT.ts
import fs from "node:fs";
import path from "node:path";
import { pathToFileURL } from "node:url";
import openapiTS, { astToString } from "openapi-typescript";
import ts from "typescript";

const [spec, out] = process.argv.slice(2);
const blob = ts.factory.createTypeReferenceNode(ts.factory.createIdentifier("Blob"));
// openapi-typescript types `format: binary` as string by default; what goes over the wire is bytes.
const ast = await openapiTS(pathToFileURL(path.resolve(spec)), {
  transform(schema) {
    return schema.format === "binary" ? blob : undefined;
  },
});
fs.writeFileSync(out, astToString(ast));
