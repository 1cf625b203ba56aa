// Vite builds the dashboard into dist/, which aros-server serves at `/`.
// Everything is bundled: the page loads nothing from another host.
import { defineConfig } from 'vite';

export default defineConfig({
  base: '/',
  build: { outDir: 'dist', emptyOutDir: true, chunkSizeWarningLimit: 1024, sourcemap: true },
});
