// Minimal host for @foxglove/studio-base@1.48.0, modelled on packages/studio-web (Root.tsx/index.tsx)
// of foxglove/studio v1.48.0. Adds probes: every PlayerState the real IterablePlayer emits is
// summarised into window.__probe (problems, presence, start/end time, topics), and errors reported
// through studio-base's reportError go to window.__probe.reportedErrors.
(function () {
  const S = self; // studio-base exports were copied onto self by the UMD wrapper
  const h = React.createElement;
  const probe = (S.__probe = { states: 0, last: undefined, problems: [], reportedErrors: [], log: [] });

  function timeToSec(t) { return t ? t.sec + t.nsec / 1e9 : undefined; }
  function summarize(state) {
    const ad = state.activeData;
    return {
      presence: state.presence,
      name: state.name,
      playerId: state.playerId,
      progress: state.progress && {
        fullyLoadedFractionRanges: state.progress.fullyLoadedFractionRanges,
      },
      problems: (state.problems || []).map((p) => ({
        severity: p.severity, message: p.message, tip: p.tip,
        error: p.error ? String(p.error && (p.error.stack || p.error.message || p.error)) : undefined,
      })),
      startTime: ad && ad.startTime, endTime: ad && ad.endTime, currentTime: ad && ad.currentTime,
      startSec: ad && timeToSec(ad.startTime), endSec: ad && timeToSec(ad.endTime),
      currentSec: ad && timeToSec(ad.currentTime),
      isPlaying: ad && ad.isPlaying,
      topics: ad ? ad.topics.map((t) => ({ name: t.name, schemaName: t.schemaName })) : [],
      topicStats: ad && ad.topicStats ? Object.fromEntries([...ad.topicStats].map(([k, v]) => [k, { numMessages: v.numMessages }])) : undefined,
      datatypeCount: ad && ad.datatypes ? ad.datatypes.size : undefined,
      saccadeDatatypes: ad && ad.datatypes ? Object.fromEntries([...ad.datatypes].filter(([k]) => k.startsWith("saccade.") && !k.includes("."+"_")).map(([k, v]) => [k, v.definitions.map((d) => d.name + ":" + d.type + (d.isArray ? "[]" : ""))])) : undefined,
    };
  }
  function wrapFactory(factory) {
    const init = factory.initialize.bind(factory);
    factory.initialize = (args) => {
      const player = init(args);
      if (!player) return player;
      S.__player = player; // lets the driver seek with the real player API
      const setListener = player.setListener.bind(player);
      player.setListener = (listener) =>
        setListener(async (state) => {
          probe.states++;
          try {
            const s = summarize(state);
            probe.last = s;
            for (const p of s.problems) {
              const key = p.severity + "|" + p.message;
              if (!probe.problems.some((q) => q.severity + "|" + q.message === key)) probe.problems.push(p);
            }
          } catch (e) { probe.log.push("summarize failed: " + e); }
          return await listener(state);
        });
      return player;
    };
    return factory;
  }
  S.setReportErrorHandler((error, type) => {
    probe.reportedErrors.push({ type, message: String(error && (error.stack || error.message || error)) });
  });

  class MemoryAppConfiguration {
    constructor(defaults) { this.values = new Map(Object.entries(defaults)); this.listeners = new Map(); }
    get(key) { return this.values.get(key); }
    async set(key, value) { this.values.set(key, value); (this.listeners.get(key) || []).forEach((cb) => cb(value)); }
    addChangeListener(key, cb) { if (!this.listeners.has(key)) this.listeners.set(key, []); this.listeners.get(key).push(cb); }
    removeChangeListener(key, cb) { const l = this.listeners.get(key) || []; const i = l.indexOf(cb); if (i >= 0) l.splice(i, 1); }
  }
  // In-memory layout storage, pre-filled with the layout from /layout.json (id "saccade") if present.
  class MemoryLayoutStorage {
    constructor(initial) { this.ns = new Map(); this.initial = initial; }
    bucket(ns) {
      if (!this.ns.has(ns)) {
        const m = new Map();
        if (this.initial) m.set(this.initial.id, this.initial);
        this.ns.set(ns, m);
      }
      return this.ns.get(ns);
    }
    async list(ns) { return [...this.bucket(ns).values()]; }
    async get(ns, id) { return this.bucket(ns).get(id); }
    async put(ns, layout) { this.bucket(ns).set(layout.id, layout); return layout; }
    async delete(ns, id) { this.bucket(ns).delete(id); }
    async importLayouts() {}
    async migrateUnnamespacedLayouts() {}
  }

  async function main() {
    const params = new URL(location.href).searchParams;
    let initialLayout;
    const layoutUrl = params.get("layoutFile");
    if (layoutUrl) {
      const data = await (await fetch(layoutUrl)).json();
      initialLayout = {
        id: params.get("layoutId") || "saccade", name: "saccade", permission: "CREATOR_WRITE",
        baseline: { data, savedAt: new Date().toISOString() }, working: undefined, syncInfo: undefined,
      };
      probe.layout = { id: initialLayout.id, panels: Object.keys(data.configById) };
    }
    S.installDevtoolsFormatters();
    S.overwriteFetch();
    await S.waitForFonts();
    await S.initI18n();
    const dataSources = [
      new S.McapLocalDataSourceFactory(),
      new S.RemoteDataSourceFactory(),
      new S.FoxgloveWebSocketDataSourceFactory(),
    ].map(wrapFactory);
    S.__factories = dataSources;
    const app = h(S.App, {
      deepLinks: [location.href],
      dataSources,
      appConfiguration: new MemoryAppConfiguration({}),
      layoutStorage: new MemoryLayoutStorage(initialLayout),
      extensionLoaders: [],
      enableLaunchPreferenceScreen: false,
      enableGlobalCss: true,
    });
    ReactDOM.render(app, document.getElementById("root"));
    probe.rendered = true;
  }
  main().catch((e) => { probe.fatal = String(e && (e.stack || e)); console.error(e); });
})();
