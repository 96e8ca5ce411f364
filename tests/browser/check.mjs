// Opens an OGA page in headless Chromium (Debian's /usr/bin/chromium), waits for its plots,
// takes a full-page screenshot and prints JSON: the console errors and each figure's SVG size.
// Usage: node check.mjs URL SCREENSHOT.png
import { chromium } from 'playwright-core';

const [url, screenshot] = process.argv.slice(2);
const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
  args: ['--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
         '--disable-background-networking', '--disable-component-update', '--disable-sync'],
});
try {
  const page = await browser.newPage({ viewport: { width: 1200, height: 900 } });
  const errors = [];
  page.on('console', (m) => { if (m.type() === 'error') errors.push(m.text()); });
  page.on('pageerror', (e) => errors.push(String(e)));
  await page.goto(url, { waitUntil: 'load', timeout: 60000 });
  await page.waitForSelector('figure svg', { timeout: 60000 });
  const plots = await page.$$eval('figure', (figures) => figures.map((f) => {
    const svg = f.querySelector('svg');
    const r = svg ? svg.getBoundingClientRect() : { width: 0, height: 0 };
    return { id: f.id, width: r.width, height: r.height, title: f.getAttribute('aria-label') };
  }));
  await page.screenshot({ path: screenshot, fullPage: true });
  console.log(JSON.stringify({ errors, plots }));
} finally {
  await browser.close();
}
