// An independent Foxglove client (npm's @foxglove/ws-protocol) against a running stribeck:
// node check.mjs ws://127.0.0.1:PORT [token]. It subscribes to every channel, offers the token
// if given, sets kv (a good value, then one out of range), calls stop, and prints one JSON
// object with what it saw; the Python test judges it.
import protocol from "@foxglove/ws-protocol";
import WebSocket from "ws";

const { FoxgloveClient } = protocol;

const [url, token] = process.argv.slice(2);
// foxglove-sdk 0.30 speaks foxglove.sdk.v1; this client offers only foxglove.websocket.v1
const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL, "foxglove.sdk.v1"]);
const client = new FoxgloveClient({ ws });
const out = { channels: {}, services: [], signals_t: [], state: 0, scene: 0, params: {}, updates: [], status: [], calls: {}, changes: [] };
const byId = new Map();
const services = new Map();
const decoder = new TextDecoder();
const wait = (ms) => new Promise((r) => setTimeout(r, ms));

client.on("advertise", (chs) => {
  for (const ch of chs) {
    out.channels[ch.topic] = { encoding: ch.encoding, schemaName: ch.schemaName, schemaEncoding: ch.schemaEncoding };
    byId.set(client.subscribe(ch.id), ch.topic);
  }
});
client.on("advertiseServices", (svcs) => {
  for (const s of svcs) {
    services.set(s.name, s.id);
    out.services.push(s.name);
  }
});
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const topic = byId.get(subscriptionId);
  if (topic === "/rig/signals") {
    const m = JSON.parse(decoder.decode(data));
    out.signals_t.push([Number(timestamp), m.t]);
  } else if (topic === "/rig/state") out.state += 1;
  else if (topic === "/rig/scene") out.scene += 1;
  else if (topic === "/rig/params") out.changes.push(JSON.parse(decoder.decode(data)));
});
client.on("parameterValues", ({ parameters, id }) => {
  for (const p of parameters) {
    if (id) out.params[id] = { ...(out.params[id] || {}), [p.name]: p.value };
    else out.updates.push([p.name, p.value]);
  }
});
client.on("status", (s) => out.status.push(s.message));
const answers = new Map();
client.on("serviceCallResponse", (r) => answers.set(r.callId, { ok: true, data: decoder.decode(r.data) }));
client.on("serviceCallFailure", (r) => answers.set(r.callId, { ok: false, message: r.message }));

async function call(name, body, callId) {
  client.sendServiceCallRequest({
    serviceId: services.get(name),
    callId,
    encoding: "json",
    data: new TextEncoder().encode(JSON.stringify(body)),
  });
  for (let i = 0; i < 100 && !answers.has(callId); i++) await wait(100);
  out.calls[name + callId] = answers.get(callId) ?? null;
}

client.on("open", async () => {
  await wait(1500); // channels advertised, subscriptions in, a second of signals
  client.subscribeParameterUpdates(["/gains/nfl/kv"]);
  client.getParameters([], "all");
  await wait(500);
  await call("stop", {}, 1); // before the token: refused where there is one
  client.setParameters([{ name: "/gains/nfl/kv", value: 321.5 }], "before-token");
  await wait(800);
  if (token) {
    client.setParameters([{ name: "/session/token", value: token }], "token");
    await wait(500);
  }
  client.setParameters([{ name: "/gains/nfl/kv", value: 37.5 }], "good");
  await wait(1000);
  client.setParameters([{ name: "/gains/nfl/kv", value: 1e9 }], "bad");
  await wait(1000);
  await call("stop", {}, 2);
  await call("mode", { mode: "fly" }, 3);
  await wait(500);
  client.close();
  process.stdout.write(JSON.stringify(out) + "\n", () => process.exit(0)); // exit once all of it is out
});
client.on("error", (e) => {
  console.error(String(e));
  process.exit(2);
});
setTimeout(() => {
  console.error("timed out");
  process.exit(3);
}, 40000);
