// The host of Foxglove Studio 1.48's App for the viewer check: what Foxglove's web app
// (packages/studio-web) passes to it, with the app settings and the layouts kept in
// memory (a fresh profile on every load) instead of localStorage and IndexedDB.
/* global React, ReactDOM */
"use strict";

class MemoryAppConfiguration {
  constructor(defaults) { this.values = new Map(Object.entries(defaults)); this.listeners = new Map(); }
  get(key) { return this.values.get(key); }
  async set(key, value) {
    this.values.set(key, value);
    for (const cb of this.listeners.get(key) ?? []) { cb(value); }
  }
  addChangeListener(key, cb) {
    if (!this.listeners.has(key)) { this.listeners.set(key, new Set()); }
    this.listeners.get(key).add(cb);
  }
  removeChangeListener(key, cb) { this.listeners.get(key)?.delete(cb); }
}

class MemoryLayoutStorage {
  constructor() { this.spaces = new Map(); }
  space(ns) {
    if (!this.spaces.has(ns)) { this.spaces.set(ns, new Map()); }
    return this.spaces.get(ns);
  }
  async list(ns) { return [...this.space(ns).values()]; }
  async get(ns, id) { return this.space(ns).get(id); }
  async put(ns, layout) { this.space(ns).set(layout.id, layout); return layout; }
  async delete(ns, id) { this.space(ns).delete(id); }
  async importLayouts({ fromNamespace, toNamespace }) {
    for (const layout of await this.list(fromNamespace)) { await this.put(toNamespace, layout); }
    this.space(fromNamespace).clear();
  }
}

// The layout browser's "Import layout" calls window.showOpenFilePicker; the check sets
// window.walkassistLayoutUrl to the layout file and the picker returns that file.
window.showOpenFilePicker = async () => {
  const url = window.walkassistLayoutUrl;
  const response = await fetch(url);
  const name = url.split("/").pop();
  const file = new File([await response.text()], name, { type: "application/json" });
  return [{ getFile: async () => file }];
};

// Errors and snackbars the app shows, for the check to read.
window.walkassistErrors = [];
window.addEventListener("error", (event) => { window.walkassistErrors.push(String(event.message)); });

async function main() {
  const S = window;
  S.installDevtoolsFormatters();
  S.overwriteFetch();
  await S.waitForFonts();
  await S.initI18n();
  const appConfiguration = new MemoryAppConfiguration({
    [S.AppSetting.SHOW_DEBUG_PANELS]: false,
    [S.AppSetting.TELEMETRY_ENABLED]: false,
    [S.AppSetting.CRASH_REPORTING_ENABLED]: false,
    [S.AppSetting.HIDE_SIGN_IN_PROMPT]: true,
    [S.AppSetting.SHOW_OPEN_DIALOG_ON_STARTUP]: false,
  });
  const dataSources = [
    new S.FoxgloveWebSocketDataSourceFactory(),
    new S.McapLocalDataSourceFactory(),
    new S.RemoteDataSourceFactory(),
  ];
  const app = React.createElement(S.App, {
    deepLinks: [window.location.href],
    dataSources,
    appConfiguration,
    layoutStorage: new MemoryLayoutStorage(),
    extensionLoaders: [],
    enableGlobalCss: true,
  });
  ReactDOM.render(React.createElement(React.StrictMode, null, app), document.getElementById("root"));
  window.walkassistRendered = true;
}

main().catch((err) => { window.walkassistErrors.push(`host: ${err.stack ?? err}`); throw err; });
