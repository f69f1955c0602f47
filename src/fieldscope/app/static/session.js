// Sessions: the whole scene as JSON (the schema of `fieldscope render --session`), saved to a file,
// loaded from one, or carried in the page's URL (#session=<base64url JSON>) so a view can be shared.

export function download(blob, name) {
  const a = document.createElement("a");
  a.href = URL.createObjectURL(blob);
  a.download = name;
  document.body.appendChild(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(a.href), 1000);
}

export function saveSession(scene) {
  download(new Blob([JSON.stringify(scene, null, 2)], { type: "application/json" }), "fieldscope-session.json");
}

export async function readSessionFile(file) {
  return JSON.parse(await file.text());
}

export function sessionUrl(scene) {
  const bytes = new TextEncoder().encode(JSON.stringify(scene));
  let binary = "";
  for (const b of bytes) binary += String.fromCharCode(b);
  const code = btoa(binary).replace(/\+/g, "-").replace(/\//g, "_").replace(/=+$/, "");
  // The query (the server's token) stays: the link opens the view for whoever may use this server.
  return `${location.origin}${location.pathname}${location.search}#session=${code}`;
}

// The scene carried by the URL, or null.
export function sessionFromUrl() {
  const match = location.hash.match(/session=([A-Za-z0-9_-]+)/);
  if (!match) return null;
  const b64 = match[1].replace(/-/g, "+").replace(/_/g, "/");
  const binary = atob(b64 + "=".repeat((4 - (b64.length % 4)) % 4));
  return JSON.parse(new TextDecoder().decode(Uint8Array.from(binary, (c) => c.charCodeAt(0))));
}
