// What each controller parameter means, for the parameter editor's labels:
// the paper's symbol, a short meaning and the SI unit, e.g. "K_Px,
// proportional gain on x_e [1/s]". Keys are parameter paths as the API
// names them (`weights.q[0]`); a path not listed here keeps its raw name.
// The symbols are those of the paper's Eqs. 9–31 and Table 1.

const Q = ['x_e', 'y_e', 'θ_e'];
const QU = ['1/m²', '1/m²', '1/rad²'];
const R = ['v', 'ω'];
const RU = ['s²/m²', 's²/rad²'];

/** Weight-matrix diagonals: Q (states) and R (inputs) of a stage cost. */
function weights(prefix, what) {
  const out = {};
  Q.forEach((e, i) => (out[`${prefix}.q[${i}]`] = [`Q${what}_${i + 1}${i + 1}`, `${what ? `${what} ` : ''}stage weight on ${e}²`, QU[i]]));
  R.forEach((u, i) => (out[`${prefix}.r[${i}]`] = [`R${what}_${i + 1}${i + 1}`, `${what ? `${what} ` : ''}input weight on ${u}²`, RU[i]]));
  return out;
}

const VARIANT = ['', 'variant: paper (the equations as printed) or improved (our choices)', '–'];

const LIMITS = {
  variant: VARIANT,
  'limits.v_max': ['v_max', 'largest |v| commanded', 'm/s'],
  'limits.w_max': ['ω_max', 'largest |ω| commanded', 'rad/s'],
};
const MPC = {
  horizon: ['N', 'prediction horizon, steps', '–'],
  dt: ['T_s', 'control period of the OCP', 's'],
  max_failures: ['', 'failed solves in a row before a safe stop', '–'],
  'reinit.reinit_position': ['', 'tube re-initialisation threshold on position', 'm'],
  'reinit.reinit_heading': ['', 'tube re-initialisation threshold on heading', 'rad'],
};

export const PARAM_INFO = {
  pd: {
    k_px: ['K_Px', 'proportional gain on x_e (Eq. 12)', '1/s'],
    k_py: ['K_Py', 'proportional gain on y_e (Eq. 13)', 'rad/(m·s)'],
    k_ptheta: ['K_Pθ', 'proportional gain on θ_e (Eq. 13)', '1/s'],
    k_dx: ['K_Dx', 'derivative gain on x_e (Eq. 12)', '–'],
    k_dtheta: ['K_Dθ', 'derivative gain on θ_e (Eq. 13)', '–'],
    feedforward: ['', 'add the reference (v_r, ω_r) as feed-forward (not in Eqs. 9–14)', '–'],
    ...LIMITS,
  },
  clf: {
    k_x: ['k_x', 'gain on x_e (Eq. 17)', '1/s'],
    k_y: ['k_y', 'gain on y_e (Eq. 18)', 'rad/m²'],
    k_theta: ['k_θ', 'gain on θ_e (Eq. 18)', '1/s'],
    ...LIMITS,
  },
  smc: {
    lambda_y: ['λ_y', 'sliding-surface weight on y_e (Eq. 21)', '1/s'],
    lambda_theta: ['λ_θ', 'sliding-surface weight on θ_e (Eq. 21)', '–'],
    'q[0]': ['q_1', 'reaching-law switching gain, surface 1 (Eq. 24)', 'm/s²'],
    'q[1]': ['q_2', 'reaching-law switching gain, surface 2 (Eq. 24)', 'rad/s²'],
    'p[0]': ['p_1', 'reaching-law proportional gain, surface 1 (Eq. 24)', '1/s'],
    'p[1]': ['p_2', 'reaching-law proportional gain, surface 2 (Eq. 24)', '1/s'],
    'phi[0]': ['φ_1', 'boundary-layer width, surface 1', 'm/s'],
    'phi[1]': ['φ_2', 'boundary-layer width, surface 2', 'rad/s'],
    min_denominator: ['', 'smallest |denominator| in Eq. 31 before it is clamped', '–'],
    ...LIMITS,
  },
  nmpc: { ...weights('weights', ''), ...MPC, ...LIMITS },
  tbnmpc: {
    ...weights('nominal', 'nominal'),
    ...weights('ancillary', 'ancillary'),
    alpha: ['α', 'tube contraction of the ancillary law', '–'],
    beta: ['β', 'tube tightening of the constraints', '–'],
    ...MPC,
    ...LIMITS,
  },
  mpsmc: {
    ...weights('nominal', 'nominal'),
    'f_aux[0]': ['F_1', 'auxiliary sliding-mode weight, v', '–'],
    'f_aux[1]': ['F_2', 'auxiliary sliding-mode weight, ω', '–'],
    'r_aux[0]': ['R_aux,11', 'auxiliary input weight, v', 's²/m²'],
    'r_aux[1]': ['R_aux,22', 'auxiliary input weight, ω', 's²/rad²'],
    lambda_y: ['λ_y', 'sliding-surface weight on y_e', '1/s'],
    lambda_theta: ['λ_θ', 'sliding-surface weight on θ_e', '–'],
    'reaching_q[0]': ['q_1', 'reaching-law switching gain, surface 1', 'm/s²'],
    'reaching_q[1]': ['q_2', 'reaching-law switching gain, surface 2', 'rad/s²'],
    'reaching_p[0]': ['p_1', 'reaching-law proportional gain, surface 1', '1/s'],
    'reaching_p[1]': ['p_2', 'reaching-law proportional gain, surface 2', '1/s'],
    ...MPC,
    ...LIMITS,
  },
};

/** The label of a parameter: "K_Px, proportional gain on x_e [1/s]". */
export function paramLabel(controller, path) {
  const info = PARAM_INFO[controller]?.[path];
  if (!info) return path;
  const [sym, meaning, unit] = info;
  return `${sym ? `${sym}, ` : ''}${meaning}${unit && unit !== '–' ? ` [${unit}]` : ''}`;
}
