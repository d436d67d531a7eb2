// The end-to-end test: the real server, the built viewer, Debian's chromium (playwright-core).
import { defineConfig } from "vitest/config";

export default defineConfig({
  test: { include: ["test/e2e/*.test.ts"], environment: "node", testTimeout: 240_000, hookTimeout: 120_000, fileParallelism: false },
});
