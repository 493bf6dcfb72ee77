// Keyboard (← ↑ →) and on-screen buttons, both turned into the same action callbacks.

import { KEY_ACTIONS } from "./game.js";

export function bindInput(root, onAction) {
  const onKey = (event) => {
    const action = KEY_ACTIONS[event.key];
    if (!action) return;
    event.preventDefault();
    onAction(action);
  };
  const onClick = (event) => {
    const button = event.target.closest("[data-action]");
    if (button && root.contains(button)) onAction(button.dataset.action);
  };
  document.addEventListener("keydown", onKey);
  root.addEventListener("click", onClick);
  return () => {
    document.removeEventListener("keydown", onKey);
    root.removeEventListener("click", onClick);
  };
}
