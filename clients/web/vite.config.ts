// Builds the viewer (viewer/) into dist/www, served by `rigstream serve` at /viewer/.
import { defineConfig } from "vite";

export default defineConfig({
  root: "viewer",
  base: "/viewer/",
  build: { outDir: "../dist/www", emptyOutDir: true, chunkSizeWarningLimit: 1024 },
});
