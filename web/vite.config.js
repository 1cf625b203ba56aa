// Vite builds the dashboard into dist/, which aros-server serves at `/`.
// Everything is bundled: the page loads nothing from another host. No
// source maps are built: the service would serve them to anyone.
import { defineConfig } from 'vite';

export default defineConfig({
  base: '/',
  build: { outDir: 'dist', emptyOutDir: true, chunkSizeWarningLimit: 1024, sourcemap: false },
});
