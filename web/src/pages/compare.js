// Comparison of any set of completed trials, as the paper reports them:
// Table 2 (RMSE per state and input, their sum), Table 3 (IAC), the T-turn
// analysis, each with the improvement over a chosen baseline,
// (baseline / trial − 1) × 100 %; an XY overlay of all paths (Fig. 8), the
// tracking errors over time (Fig. 7) and the control inputs (Fig. 9); and
// export links. Errors can be judged against the EKF estimate (the
// paper's way) or against the simulator's ground truth.

import { downloadLink, get, post } from '../api.js';
import { CONTROLLER_COLORS, mapChart, segmentDatasets, boundsOf, fitEqual, timeChart, xy } from '../charts.js';
import { errorBox, fmt, h, pct } from '../dom.js';

const STATES = [
  ['x', 'x [m]'],
  ['y', 'y [m]'],
  ['theta', 'θ [rad]'],
  ['v', 'v [m/s]'],
  ['omega', 'ω [rad/s]'],
  ['sum', 'sum'],
];

function label(row, all) {
  const same = all.filter((r) => r.controller === row.controller).length > 1;
  return same ? `${row.controller.toUpperCase()} #${row.trial_id}` : row.controller.toUpperCase();
}

function colorOf(row, i) {
  return CONTROLLER_COLORS[row.controller] && i < 12 ? CONTROLLER_COLORS[row.controller] : `hsl(${(i * 67) % 360} 60% 45%)`;
}

function table(caption, cols, rows, testid) {
  return h(
    'table',
    { class: 'grid metrics', dataset: { testid } },
    h('caption', {}, caption),
    h(
      'thead',
      {},
      h(
        'tr',
        {},
        cols.map((c) => h('th', {}, c)),
      ),
    ),
    h(
      'tbody',
      {},
      rows.map((r) =>
        h(
          'tr',
          { class: r.baseline ? 'baseline' : '' },
          r.cells.map((c, i) => h(i === 0 ? 'th' : 'td', { class: i ? 'num' : '' }, c)),
        ),
      ),
    ),
  );
}

/** The comparison's numbers as CSV, for a spreadsheet. */
function metricsCsv(data, truth) {
  const rk = truth ? 'rmse_truth' : 'rmse';
  const tk = truth ? 'tturn_truth' : 'tturn';
  const head = [
    'trial_id',
    'controller',
    ...STATES.map(([k]) => `rmse_${k}`),
    'iac_v',
    'iac_omega',
    'iac_sum',
    'tturn_small',
    'tturn_large',
    'tturn_change_pct',
    'improvement_rmse_sum_pct',
    'improvement_iac_sum_pct',
  ];
  const lines = data.trials.map((r) =>
    [
      r.trial_id,
      r.controller,
      ...STATES.map(([k]) => r[rk][k]),
      r.iac.v,
      r.iac.omega,
      r.iac.sum,
      r[tk].small,
      r[tk].large,
      r[tk].change_pct,
      r.improvement_pct[rk].sum,
      r.improvement_pct.iac.sum,
    ].join(','),
  );
  return `# errors against ${truth ? 'ground truth' : 'the EKF estimate'}; baseline trial ${data.baseline}\n${head.join(',')}\n${lines.join('\n')}\n`;
}

export function render(el, r) {
  const ids = (r.query.get('ids') || '')
    .split(',')
    .map(Number)
    .filter((x) => Number.isInteger(x) && x > 0);
  const msg = h('div');
  const baselineSel = h('select', { id: 'baseline' });
  const truthSel = h(
    'select',
    { id: 'against' },
    h('option', { value: 'estimate' }, 'EKF estimate (as the paper)'),
    h('option', { value: 'truth' }, 'ground truth (simulator)'),
  );
  const tables = h('div', { class: 'tables' });
  const exportsEl = h('div', { class: 'exports', dataset: { testid: 'exports' } });
  const figs = h('div', { class: 'figs' });
  el.append(
    h('h1', {}, 'Comparison'),
    h('div', { class: 'toolbar' }, h('label', {}, 'Baseline ', baselineSel), h('label', {}, 'Errors against ', truthSel)),
    msg,
    tables,
    exportsEl,
    figs,
  );
  if (!ids.length) {
    msg.replaceChildren(
      h(
        'p',
        {},
        'Choose trials to compare on the ',
        h('a', { href: '#/trials?status=completed' }, 'trials page'),
        ', or run a ',
        h('a', { href: '#/simulate' }, 'simulation'),
        '.',
      ),
    );
    return;
  }
  let charts = [];
  let data = null;
  let closed = false; // after cleanup: late fetches and frames do nothing
  let series = null;

  const drawTables = () => {
    const truth = truthSel.value === 'truth';
    const rk = truth ? 'rmse_truth' : 'rmse';
    const tk = truth ? 'tturn_truth' : 'tturn';
    const rows = data.trials;
    const base = rows.find((x) => x.trial_id === data.baseline);
    const bl = base ? label(base, rows) : '?';
    tables.replaceChildren(
      table(
        `Table 2: RMSE against the ${truth ? 'ground truth' : 'EKF estimate'}; improvement over ${bl}`,
        ['Controller', ...STATES.map(([, l]) => l), 'Improvement'],
        rows.map((x) => ({
          baseline: x.trial_id === data.baseline,
          cells: [label(x, rows), ...STATES.map(([k]) => fmt(x[rk][k], 4)), pct(x.improvement_pct[rk].sum)],
        })),
        'table2',
      ),
      table(
        `Table 3: integral of absolute control, IAC = ∫|u| dt; improvement over ${bl}`,
        ['Controller', 'IAC v [m]', 'IAC ω [rad]', 'sum', 'Improvement'],
        rows.map((x) => ({
          baseline: x.trial_id === data.baseline,
          cells: [label(x, rows), fmt(x.iac.v, 2), fmt(x.iac.omega, 2), fmt(x.iac.sum, 2), pct(x.improvement_pct.iac.sum)],
        })),
        'table3',
      ),
      table(
        'T-turns: RMSE sum over the small and the large T-turn sections',
        ['Controller', 'small T-turn', 'large T-turn', 'large vs small'],
        rows.map((x) => ({ baseline: false, cells: [label(x, rows), fmt(x[tk].small, 4), fmt(x[tk].large, 4), pct(x[tk].change_pct)] })),
        'tturn',
      ),
      table(
        'Run details',
        [
          'Controller',
          'trial',
          'duration [s]',
          'EKF position RMS [m]',
          'max position error [m]',
          'solve median [µs]',
          'solve p99 [µs]',
          'non-nominal steps',
          'seed / terrain / plant',
        ],
        rows.map((x) => ({
          baseline: false,
          cells: [
            label(x, rows),
            h('a', { href: `#/live/${x.trial_id}` }, `#${x.trial_id}`),
            fmt(x.duration_s, 1),
            `${fmt(x.localization?.position_rms_m, 3)} / ${fmt(x.localization?.position_rms_rtk_m, 3)}`,
            fmt(x.max_errors?.position_m, 3),
            fmt(x.solver?.median_us, x.solver?.median_us < 10 ? 1 : 0),
            fmt(x.solver?.p99_us, x.solver?.p99_us < 10 ? 1 : 0),
            x.solver ? `${x.solver.non_nominal_steps} / ${x.solver.control_steps}` : '–',
            x.config ? `${x.config.seed} / ${x.config.terrain} / ${x.config.plant}` : '–',
          ],
        })),
        'details',
      ),
    );
    const csv = URL.createObjectURL(new Blob([metricsCsv(data, truth)], { type: 'text/csv' }));
    exportsEl.replaceChildren(
      h('strong', {}, 'Export: '),
      h('a', { href: csv, download: `aros-comparison-${ids.join('-')}.csv`, dataset: { testid: 'export-metrics' } }, 'metrics CSV'),
      ...rows.map((x) =>
        h(
          'span',
          {},
          ` · ${label(x, rows)}: `,
          downloadLink(`/trials/${x.trial_id}/telemetry`, { format: 'csv' }, 'CSV'),
          ' ',
          downloadLink(`/trials/${x.trial_id}/telemetry`, { format: 'mcap' }, 'MCAP'),
        ),
      ),
    );
  };

  const drawFigs = async () => {
    charts.forEach((c) => c.destroy());
    charts = [];
    const rows = data.trials;
    const truth = truthSel.value === 'truth';
    const canvas = (testid) => {
      const c = h('canvas', { dataset: { testid } });
      return [c, h('div', { class: 'chart' }, c)];
    };
    const [xyC, xyBox] = canvas('fig8');
    const [exC, exBox] = canvas('fig7-x');
    const [eyC, eyBox] = canvas('fig7-y');
    const [etC, etBox] = canvas('fig7-theta');
    const [vC, vBox] = canvas('fig9-v');
    const [wC, wBox] = canvas('fig9-omega');
    figs.replaceChildren(
      h('h2', {}, `Fig. 8: paths in the XY plane (${truth ? 'true' : 'estimated'} positions)`),
      h('div', { class: 'map-wrap', style: 'height:520px' }, xyC),
      h('h2', {}, 'Fig. 7: tracking error per state over time (robot frame, Eq. 5)'),
      h('div', { class: 'chart-row' }, exBox, eyBox, etBox),
      h('h2', {}, 'Fig. 9: control inputs against the reference'),
      h('div', { class: 'chart-row' }, vBox, wBox),
    );
    const first = series[0];
    const pathPts = first.x_ref.map((x, i) => ({ x, y: first.y_ref[i], segment: first.segment[i] }));
    const ds = segmentDatasets(pathPts).map((d) => ({ ...d, label: d.label.replace('path', 'reference'), borderWidth: 3, borderColor: `${d.borderColor}66` }));
    rows.forEach((x, i) => {
      const s = series[i];
      ds.push({
        label: label(x, rows),
        data: xy(truth ? s.x : s.x_est, truth ? s.y : s.y_est),
        showLine: true,
        pointRadius: 0,
        borderWidth: 1.2,
        borderColor: colorOf(x, i),
        backgroundColor: colorOf(x, i),
      });
    });
    const refit = () => !closed && fitEqual(xyChart, boundsOf(pathPts));
    const xyChart = mapChart(xyC, ds, { onResize: () => requestAnimationFrame(refit) });
    charts.push(xyChart);
    requestAnimationFrame(refit);
    const per = (key) => rows.map((x, i) => ({ label: label(x, rows), color: colorOf(x, i), data: xy(series[i].t, series[i][key]) }));
    charts.push(timeChart(exC, { title: 'x_e', yLabel: 'x_e [m]', series: per('e_x') }));
    charts.push(timeChart(eyC, { title: 'y_e', yLabel: 'y_e [m]', series: per('e_y') }));
    charts.push(timeChart(etC, { title: 'θ_e', yLabel: 'θ_e [rad]', series: per('e_theta') }));
    const ref = (key) => ({ label: 'reference', color: '#000', dash: [6, 4], width: 1, data: xy(first.t, first[key]) });
    charts.push(timeChart(vC, { title: 'v', yLabel: 'v [m/s]', series: [...per('v_cmd'), ref('v_ref')] }));
    charts.push(timeChart(wC, { title: 'ω', yLabel: 'ω [rad/s]', series: [...per('omega_cmd'), ref('omega_ref')] }));
  };

  const load = async (baseline) => {
    msg.replaceChildren(h('p', { class: 'hint' }, 'Loading…'));
    data = await post('/comparisons', { trial_ids: ids, ...(baseline ? { baseline } : {}) });
    if (closed) return;
    msg.replaceChildren();
    baselineSel.replaceChildren(
      ...data.trials.map((x) => h('option', { value: x.trial_id, selected: x.trial_id === data.baseline }, `${label(x, data.trials)} (trial #${x.trial_id})`)),
    );
    history.replaceState(null, '', `#/compare?ids=${ids.join(',')}&baseline=${data.baseline}`);
    // Ground truth exists only in simulated worlds: a real robot's trial has
    // none (null, not zero), and then the comparison is against the estimate.
    const allTruth = data.trials.every((x) => x.rmse_truth != null);
    const truthOpt = truthSel.querySelector('option[value="truth"]');
    truthOpt.disabled = !allTruth;
    truthOpt.textContent = allTruth ? 'ground truth (simulator)' : 'ground truth (simulations only)';
    if (!allTruth) truthSel.value = 'estimate';
    drawTables();
    if (!series) {
      series = await Promise.all(data.trials.map((x) => get(`/trials/${x.trial_id}/series?points=2000`)));
      if (closed) return;
      await drawFigs();
    }
  };
  baselineSel.addEventListener('change', () => load(Number(baselineSel.value)).catch((e) => msg.replaceChildren(errorBox(e))));
  truthSel.addEventListener('change', () => {
    drawTables();
    drawFigs();
  });
  const want = Number(r.query.get('baseline')) || null;
  load(want).catch((e) => msg.replaceChildren(errorBox(e)));
  return () => {
    closed = true;
    charts.forEach((c) => c.destroy());
  };
}
