// The co-pilot's API from a dashboard page: the Bearer token, JSON requests, the live stream.
//
// Where the API wants a token (a non-loopback --api), the instructor opens /#token=TOKEN: the
// fragment never reaches the server; the token moves to this tab's sessionStorage and out of the
// address bar. A request answered 401 shows the page's #token-form to enter it instead. HTTP
// requests send it as "Authorization: Bearer"; the WebSocket, which cannot set headers, as
// ?access_token= (RFC 6750 2.3; copilot/api_security.py).

const KEY = "copilot.token";

function tokenFromFragment() {
  const match = /(?:^|&)token=([^&]*)/.exec(location.hash.slice(1));
  if (match) {
    sessionStorage.setItem(KEY, decodeURIComponent(match[1]));
    history.replaceState(null, "", location.pathname + location.search);
  }
}

export function token() {
  return sessionStorage.getItem(KEY);
}

export class ApiError extends Error {
  constructor(status, detail) {
    super(detail);
    this.status = status;
  }
}

// Show the page's token form (it reloads the page with the token entered).
function askForToken() {
  const form = document.getElementById("token-form");
  if (!form || !form.hidden) return;
  form.hidden = false;
  form.querySelector("input").focus();
  form.addEventListener("submit", (event) => {
    event.preventDefault();
    sessionStorage.setItem(KEY, form.querySelector("input").value.trim());
    location.reload();
  }, { once: true });
}

// fetch(path) as JSON; throws ApiError with the API's reason on a 4xx/5xx.
export async function request(method, path, body) {
  const headers = {};
  if (token()) headers.Authorization = `Bearer ${token()}`;
  if (body !== undefined) headers["Content-Type"] = "application/json";
  const response = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
  const answer = await response.json().catch(() => null);
  if (response.status === 401) askForToken();
  if (!response.ok) throw new ApiError(response.status, answer?.detail ?? response.statusText);
  return answer;
}

// Open WS /stream; onMessage(json) per message, onState("live" | "disconnected") on each change.
// A closed or silent (3 s) stream is reopened, 0.5 s after the first failure, up to 5 s apart.
export function stream(onMessage, onState) {
  const query = token() ? `?access_token=${encodeURIComponent(token())}` : "";
  const url = `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/stream${query}`;
  let delay = 500, socket = null, watchdog = null, state = null;
  const report = (next) => { if (next !== state) onState(state = next); };

  function open() {
    socket = new WebSocket(url);
    socket.onmessage = (event) => {
      delay = 500;
      clearTimeout(watchdog);
      watchdog = setTimeout(() => socket.close(), 3000);
      report("live");
      onMessage(JSON.parse(event.data));
    };
    socket.onclose = () => {
      clearTimeout(watchdog);
      report("disconnected");
      setTimeout(open, delay);
      delay = Math.min(2 * delay, 5000);
    };
  }
  open();
}

tokenFromFragment();
