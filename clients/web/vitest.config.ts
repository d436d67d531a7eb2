// Unit tests of the client library (codec vectors, wire messages, pose maths).
import { defineConfig } from "vitest/config";

export default defineConfig({
  test: { include: ["test/*.test.ts"], environment: "node" },
});
