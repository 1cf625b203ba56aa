// The header's page links on any screen: the links that fit stay in the
// bar, the rest go into a "More" menu at its end (the "priority+" pattern),
// so no page hides in a sideways-scrolling strip and the header stays one
// line with the E-STOP on it. Which links fit is measured, not guessed from
// a breakpoint: it depends on the role (a viewer has fewer links), the font
// and the width.

const nav = document.getElementById('nav');
const links = [...nav.querySelectorAll(':scope > a')];
const more = document.createElement('div');
more.className = 'more';
more.innerHTML =
  '<button type="button" class="more-button" aria-haspopup="true" aria-expanded="false" aria-controls="more-menu">More ▾</button><div id="more-menu" class="more-menu" role="menu" hidden></div>';
nav.after(more);
const button = more.querySelector('button');
const menu = more.querySelector('.more-menu');
// The menu's copy of each link, in the same order.
const copies = links.map((a) => {
  const c = a.cloneNode(true);
  c.setAttribute('role', 'menuitem');
  c.addEventListener('click', () => close());
  menu.append(c);
  return c;
});

function open() {
  menu.hidden = false;
  button.setAttribute('aria-expanded', 'true');
  (copies.find((c) => !c.hidden) || button).focus();
}
function close(focusButton = false) {
  if (menu.hidden) return;
  menu.hidden = true;
  button.setAttribute('aria-expanded', 'false');
  if (focusButton) button.focus();
}
button.addEventListener('click', () => (menu.hidden ? open() : close()));
more.addEventListener('keydown', (e) => {
  if (e.key === 'Escape') close(true);
});
document.addEventListener('click', (e) => {
  if (!more.contains(e.target)) close();
});

/** Lays the links out again: called on resize and when the role, and so
 * the set of links, changes. */
export function fitNav() {
  // Links a role may not use are hidden by main.js (a.hidden); those stay
  // out of both the bar and the menu.
  const allowed = links.map((a) => !a.dataset.hiddenByRole);
  links.forEach((a, i) => (a.hidden = !allowed[i]));
  more.hidden = true;
  copies.forEach((c) => (c.hidden = true));
  if (nav.scrollWidth <= nav.clientWidth) return;
  // Moves links into the menu from the end until the rest and the button fit.
  more.hidden = false;
  for (let i = links.length - 1; i >= 0 && nav.scrollWidth > nav.clientWidth; i--) {
    if (!allowed[i]) continue;
    links[i].hidden = true;
    copies[i].hidden = false;
  }
  showActive();
}

/** Marks the current page in the bar and in the menu; the button says
 * which page is open when that page's link is in the menu. */
export function showActive(page) {
  const href = page ? `#/${page}` : location.hash.split('?')[0].split('/').slice(0, 2).join('/');
  let inMenu = null;
  links.forEach((a, i) => {
    const on = a.getAttribute('href') === href;
    a.classList.toggle('active', on);
    copies[i].classList.toggle('active', on);
    if (on) {
      a.setAttribute('aria-current', 'page');
      copies[i].setAttribute('aria-current', 'page');
    } else {
      a.removeAttribute('aria-current');
      copies[i].removeAttribute('aria-current');
    }
    if (on && a.hidden && !copies[i].hidden) inMenu = a.textContent;
  });
  button.textContent = inMenu ? `${inMenu} ▾` : 'More ▾';
  button.classList.toggle('active', !!inMenu);
}

/** Shows or hides the links a role may use (`data-role` links). */
export function allowRoles(can) {
  links.forEach((a) => {
    if (a.dataset.role && !can(a.dataset.role)) a.dataset.hiddenByRole = '1';
    else delete a.dataset.hiddenByRole;
  });
  fitNav();
}

let pending = 0;
window.addEventListener('resize', () => {
  cancelAnimationFrame(pending);
  pending = requestAnimationFrame(fitNav);
});
