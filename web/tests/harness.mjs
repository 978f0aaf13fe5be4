// Shared by the browser tests and the speed script: a static server on
// 127.0.0.1 (web/dist at /, the repository's fixtures at /fixtures/) and
// headless Chromium driven by playwright-core.

import http from 'node:http';
import { readFile, stat } from 'node:fs/promises';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { chromium } from 'playwright-core';

export const root = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '..', '..');
const dist = path.join(root, 'web', 'dist');
const fixtures = path.join(root, 'fixtures');

const types = {
  '.html': 'text/html; charset=utf-8',
  '.js': 'text/javascript; charset=utf-8',
  '.mjs': 'text/javascript; charset=utf-8',
  '.css': 'text/css; charset=utf-8',
  '.wasm': 'application/wasm',
  '.json': 'application/json',
  '.png': 'image/png',
};

/** Serves web/dist and fixtures/; resolves to { url, close }. */
export function serve() {
  const server = http.createServer(async (req, res) => {
    try {
      const url = new URL(req.url, 'http://127.0.0.1');
      let file;
      if (url.pathname === '/__blank.html') {
        res.writeHead(200, { 'content-type': types['.html'] });
        res.end('<!doctype html><meta charset="utf-8"><link rel="icon" href="data:,"><title>mvtap test</title>');
        return;
      }
      const rel = decodeURIComponent(url.pathname);
      if (rel.startsWith('/fixtures/')) file = path.join(fixtures, rel.slice('/fixtures/'.length));
      else file = path.join(dist, rel === '/' ? 'index.html' : rel.slice(1));
      const base = rel.startsWith('/fixtures/') ? fixtures : dist;
      if (!file.startsWith(base + path.sep) || !(await stat(file)).isFile()) throw new Error('not found');
      const body = await readFile(file);
      res.writeHead(200, {
        'content-type': types[path.extname(file)] ?? 'application/octet-stream',
        'cache-control': 'no-store',
      });
      res.end(body);
    } catch {
      res.writeHead(404, { 'content-type': 'text/plain' });
      res.end('not found');
    }
  });
  return new Promise((resolve) => {
    server.listen(0, '127.0.0.1', () => {
      const { port } = server.address();
      resolve({ url: `http://127.0.0.1:${port}`, close: () => new Promise((r) => server.close(r)) });
    });
  });
}

/** Headless Chromium (Debian's /usr/bin/chromium unless CHROMIUM says otherwise). */
export async function launch(userDataDir) {
  return chromium.launchPersistentContext(userDataDir, {
    executablePath: process.env.CHROMIUM ?? '/usr/bin/chromium',
    headless: true,
    args: [
      '--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
      '--disable-background-networking', '--disable-component-update', '--disable-sync',
    ],
    viewport: { width: 1440, height: 900 },
    deviceScaleFactor: 1,
  });
}
