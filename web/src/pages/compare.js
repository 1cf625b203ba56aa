// Comparison of any set of completed trials, as the paper reports them:
// Table 2 (RMSE per state and input, their sum), Table 3 (IAC), the T-turn
// analysis, each with the improvement over a chosen baseline,
// (baseline / trial − 1) × 100 %, and the paper's own field values beside
// ours; the best value of each column is marked. Runs of one controller
// over several seeds also get mean ± σ. Then an XY overlay of all paths
// among the orchard's trees (Fig. 8), the tracking errors over time
// (Fig. 7) and the control inputs (Fig. 9), with linked x-zoom and PNG/SVG
// export; and export links. Errors can be judged against the EKF estimate
// (the paper's way) or against the simulator's ground truth.

import { downloadLink, get, post } from '../api.js';
import { boundsOf, chartTools, fitEqual, linkX, mapChart, orchardDatasets, runStyle, segmentDatasets, timeChart, xy } from '../charts.js';
import { errorBox, fmt, h, pct } from '../dom.js';

/** Controllers with no optimiser: their solve time is not a solver's. */
const CLOSED_FORM = new Set(['pd', 'clf', 'smc']);

/** What each number means, for the column headers' tooltips. */
const MEANING = {
  x: 'RMSE of the x position against the reference over the whole trial (Table 2)',
  y: 'RMSE of the y position against the reference (Table 2)',
  theta: 'RMSE of the heading against the reference (Table 2)',
  v: 'RMSE of the commanded linear velocity against the reference v_r (Table 2)',
  omega: 'RMSE of the commanded angular velocity against the reference ω_r (Table 2)',
  sum: 'sum of the five RMSE columns, the paper’s ranking figure (Table 2)',
  improvement: 'improvement over the baseline, (baseline / this − 1) × 100 %: positive is better',
  iac_v: 'integral of absolute control, ∫|v| dt over the trial: the distance commanded (Table 3)',
  iac_omega: 'integral of absolute control, ∫|ω| dt: the turning commanded (Table 3)',
  iac_sum: 'IAC v + IAC ω (Table 3): lower is less control effort',
  tturn: 'RMSE sum over the small and the large T-turn sections, and how much worse the large one is (Sec. 5)',
};

const mean = (a) => a.reduce((x, y) => x + y, 0) / a.length;
const sd = (a) => (a.length > 1 ? Math.sqrt(a.reduce((x, y) => x + (y - mean(a)) ** 2, 0) / (a.length - 1)) : 0);

const STATES = [
  ['x', 'x [m]'],
  ['y', 'y [m]'],
  ['theta', 'θ [rad]'],
  ['v', 'v [m/s]'],
  ['omega', 'ω [rad/s]'],
  ['sum', 'sum'],
];

/** "PD", "PD (paper)", "PD #3" when one controller ran more than once. */
function label(row, all) {
  const same = all.filter((r) => r.controller === row.controller).length > 1;
  const name = `${row.controller.toUpperCase()}${row.variant === 'paper' ? ' (paper)' : ''}`;
  return same ? `${name} #${row.trial_id}` : name;
}

/** A row's line style: its controller's colour, and which of that
 * controller's runs it is (shade and dash), from the controller, never
 * from the row's place in the list. */
function styleOf(row, all) {
  const k = all.filter((r) => r.controller === row.controller).findIndex((r) => r.trial_id === row.trial_id);
  return runStyle(row.controller, Math.max(0, k));
}

/** A controller's name as a legend groups its runs. */
const groupOf = (row) => `${row.controller.toUpperCase()}${row.variant === 'paper' ? ' (paper)' : ''}`;

/** A metrics table. `cols` are labels or [label, tooltip]; a row is
 * {cells, baseline?, paper?, values?}: `values[i]` is the number in cell i
 * that the best-of-column mark compares (lower is better), per block
 * (our runs, the paper's rows). */
function table(caption, cols, rows, testid) {
  const best = new Map();
  for (const block of [false, true]) {
    const mine = rows.filter((r) => !!r.paper === block && r.values);
    const n = Math.max(0, ...mine.map((r) => r.values.length));
    for (let i = 0; i < n; i++) {
      const vals = mine.map((r) => r.values[i]).filter((v) => v != null && Number.isFinite(v));
      if (vals.length > 1) best.set(`${block}:${i}`, Math.min(...vals));
    }
  }
  // A column's meaning is shown under the table on a press of its ⓘ (by
  // mouse, touch or keyboard alike), not only in a hover tooltip.
  const help = h('p', { class: 'col-help', role: 'status', hidden: true, dataset: { testid: `${testid}-help` } });
  const info = (label, meaning) =>
    h(
      'button',
      {
        type: 'button',
        class: 'info',
        'aria-label': `What “${label}” means`,
        'aria-expanded': 'false',
        onclick: (e) => {
          const same = !help.hidden && help.dataset.col === label;
          help.hidden = same;
          help.dataset.col = label;
          help.textContent = `${label}: ${meaning}.`;
          help
            .closest('.table-scroll')
            .querySelectorAll('button.info')
            .forEach((b) => b.setAttribute('aria-expanded', 'false'));
          e.currentTarget.setAttribute('aria-expanded', String(!same));
        },
      },
      'ⓘ',
    );
  return h(
    'div',
    { class: 'table-scroll' },
    h(
      'table',
      { class: 'grid metrics', dataset: { testid } },
      h('caption', {}, caption),
      h(
        'thead',
        {},
        h(
          'tr',
          {},
          cols.map((c) => (Array.isArray(c) ? h('th', { title: c[1] }, c[0], ' ', info(c[0], c[1])) : h('th', {}, c))),
        ),
      ),
      h(
        'tbody',
        {},
        rows.map((r) =>
          h(
            'tr',
            { class: [r.baseline ? 'baseline' : '', r.paper ? 'paper-row' : ''].join(' ').trim() },
            r.cells.map((c, i) => {
              const v = r.values?.[i];
              const isBest = v != null && best.get(`${!!r.paper}:${i}`) === v;
              return h(
                i === 0 ? 'th' : 'td',
                { class: [i ? 'num' : '', isBest ? 'best' : ''].join(' ').trim(), title: isBest ? 'best in this column' : null },
                c,
              );
            }),
          ),
        ),
      ),
    ),
    help,
  );
}

/** Our runs grouped by controller when a controller ran over several seeds:
 * [{controller, n, seeds, pick(f) → mean ± σ}] */
function seedGroups(rows) {
  const by = new Map();
  for (const r of rows) {
    if (!by.has(r.controller)) by.set(r.controller, []);
    by.get(r.controller).push(r);
  }
  return [...by.entries()].filter(([, rs]) => rs.length > 1).map(([controller, rs]) => ({ controller, rows: rs, seeds: rs.map((r) => r.config?.seed) }));
}

const pm = (vals, digits) => `${fmt(mean(vals), digits)} ± ${fmt(sd(vals), digits)}`;

/** The paper's own improvement of a controller over the baseline's
 * controller, from its tables (null when the paper has no such row). */
function paperImprovement(x, paperRows, base, group) {
  const b = paperRows.find((p) => p.controller === base?.controller)?.paper;
  if (!b) return null;
  const key = 'sum';
  return (b[group][key] / x.paper[group][key] - 1) * 100;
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
  return `# errors against ${truth ? 'ground truth' : 'the EKF estimate'}; baseline: the mean of trials ${(data.baseline_runs || [data.baseline]).join(' ')}\n${head.join(',')}\n${lines.join('\n')}\n`;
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
    const baseRuns = rows.filter((x) => (data.baseline_runs || [data.baseline]).includes(x.trial_id));
    const bl = !base
      ? '?'
      : baseRuns.length > 1
        ? `${groupOf(base)}, the mean of its ${baseRuns.length} runs (${baseRuns.map((x) => `#${x.trial_id}`).join(', ')})`
        : label(base, rows);
    const baseMean = (f) => mean(baseRuns.map(f).filter((n) => n != null && Number.isFinite(n)));
    const paperRows = [...new Map(rows.filter((x) => x.paper).map((x) => [x.controller, x])).values()];
    const groups = seedGroups(rows);
    const stateCols = STATES.map(([k, l]) => [l, MEANING[k]]);
    const noSolver = (x) => CLOSED_FORM.has(x.controller);
    const solve = (x, k) => (noSolver(x) ? 'n/a' : fmt(x.solver?.[k], x.solver?.[k] < 10 ? 1 : 0));
    tables.replaceChildren(
      table(
        `Table 2: RMSE against the ${truth ? 'ground truth' : 'EKF estimate'}; improvement over ${bl}. Paper: the field values of its Table 2.`,
        ['Controller', ...stateCols, ['Improvement', MEANING.improvement]],
        [
          ...rows.map((x) => ({
            baseline: x.trial_id === data.baseline,
            cells: [label(x, rows), ...STATES.map(([k]) => fmt(x[rk][k], 4)), pct(x.improvement_pct[rk].sum)],
            values: [null, ...STATES.map(([k]) => x[rk][k]), null],
          })),
          ...paperRows.map((x) => ({
            paper: true,
            cells: [`paper: ${x.controller.toUpperCase()}`, ...STATES.map(([k]) => fmt(x.paper.rmse[k], 4)), pct(paperImprovement(x, paperRows, base, 'rmse'))],
            values: [null, ...STATES.map(([k]) => x.paper.rmse[k]), null],
          })),
        ],
        'table2',
      ),
      table(
        `Table 3: integral of absolute control, IAC = ∫|u| dt; improvement over ${bl}. Paper: its Table 3 (1538 s field trial).`,
        ['Controller', ['IAC v [m]', MEANING.iac_v], ['IAC ω [rad]', MEANING.iac_omega], ['sum', MEANING.iac_sum], ['Improvement', MEANING.improvement]],
        [
          ...rows.map((x) => ({
            baseline: x.trial_id === data.baseline,
            cells: [label(x, rows), fmt(x.iac.v, 2), fmt(x.iac.omega, 2), fmt(x.iac.sum, 2), pct(x.improvement_pct.iac.sum)],
            values: [null, x.iac.v, x.iac.omega, x.iac.sum, null],
          })),
          ...paperRows.map((x) => ({
            paper: true,
            cells: [
              `paper: ${x.controller.toUpperCase()}`,
              fmt(x.paper.iac.v, 2),
              fmt(x.paper.iac.omega, 2),
              fmt(x.paper.iac.sum, 2),
              pct(paperImprovement(x, paperRows, base, 'iac')),
            ],
            values: [null, x.paper.iac.v, x.paper.iac.omega, x.paper.iac.sum, null],
          })),
        ],
        'table3',
      ),
      groups.length
        ? table(
            'Over seeds: mean ± σ (sample standard deviation) of the runs of each controller',
            [
              'Controller',
              'runs (seeds)',
              ['RMSE sum', MEANING.sum],
              ['RMSE x [m]', MEANING.x],
              ['RMSE y [m]', MEANING.y],
              ['RMSE θ [rad]', MEANING.theta],
              ['RMSE v [m/s]', MEANING.v],
              ['RMSE ω [rad/s]', MEANING.omega],
              ['IAC sum', MEANING.iac_sum],
              ['large vs small T-turn', MEANING.tturn],
              ['Improvement (RMSE sum)', `${MEANING.improvement}; of this controller's mean over the baseline's mean`],
              ['Improvement (IAC sum)', `${MEANING.improvement}; of this controller's mean IAC over the baseline's mean`],
            ],
            groups.map((g) => {
              const v = (f) => g.rows.map(f).filter((n) => n != null && Number.isFinite(n));
              return {
                cells: [
                  g.controller.toUpperCase(),
                  `${g.rows.length} (${g.seeds.join(', ')})`,
                  pm(
                    v((x) => x[rk].sum),
                    4,
                  ),
                  pm(
                    v((x) => x[rk].x),
                    4,
                  ),
                  pm(
                    v((x) => x[rk].y),
                    4,
                  ),
                  pm(
                    v((x) => x[rk].theta),
                    4,
                  ),
                  pm(
                    v((x) => x[rk].v),
                    4,
                  ),
                  pm(
                    v((x) => x[rk].omega),
                    4,
                  ),
                  pm(
                    v((x) => x.iac.sum),
                    1,
                  ),
                  `${pm(
                    v((x) => x[tk].change_pct),
                    1,
                  )} %`,
                  pct((baseMean((x) => x[rk].sum) / mean(v((x) => x[rk].sum)) - 1) * 100),
                  pct((baseMean((x) => x.iac.sum) / mean(v((x) => x.iac.sum)) - 1) * 100),
                ],
                values: [
                  null,
                  null,
                  mean(v((x) => x[rk].sum)),
                  mean(v((x) => x[rk].x)),
                  mean(v((x) => x[rk].y)),
                  mean(v((x) => x[rk].theta)),
                  mean(v((x) => x[rk].v)),
                  mean(v((x) => x[rk].omega)),
                  mean(v((x) => x.iac.sum)),
                  null,
                  null,
                  null,
                ],
              };
            }),
            'seeds',
          )
        : null,
      table(
        'T-turns: RMSE sum over the small and the large T-turn sections; paper: its Sec. 5 analysis',
        [
          'Controller',
          ['small T-turn', MEANING.tturn],
          ['large T-turn', MEANING.tturn],
          ['large vs small', 'positive: the large turn is tracked worse'],
          'paper: large vs small',
        ],
        rows.map((x) => ({
          cells: [label(x, rows), fmt(x[tk].small, 4), fmt(x[tk].large, 4), pct(x[tk].change_pct), x.paper ? pct(x.paper.tturn_change_pct) : '–'],
          values: [null, x[tk].small, x[tk].large, null, null],
        })),
        'tturn',
      ),
      table(
        'Run details',
        [
          'Controller',
          'trial',
          'duration [s]',
          ['EKF position RMS [m]', 'RMS distance between the EKF estimate and the true position (all / RTK-fixed samples); simulations only'],
          ['max position error [m]', 'largest distance from the reference, against ground truth'],
          ['solve median [µs]', 'median time of one controller step; n/a for the closed-form controllers (PD, CLF, SMC), which solve nothing'],
          ['solve p99 [µs]', '99th percentile of the step time; n/a for closed-form controllers'],
          ['non-nominal steps', 'control steps that fell back (a failed or capped solve), of all control steps'],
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
            solve(x, 'median_us'),
            solve(x, 'p99_us'),
            x.solver && !noSolver(x) ? `${x.solver.non_nominal_steps} / ${x.solver.control_steps}` : noSolver(x) ? 'n/a' : '–',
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
          downloadLink(`/trials/${x.trial_id}/telemetry`, { format: 'mcap' }, 'MCAP (ROS 2)'),
        ),
      ),
    );
  };

  let orchard = null; // the trials' orchard, for Fig. 8's trees
  const drawFigs = async () => {
    charts.forEach((c) => c.destroy());
    charts = [];
    const rows = data.trials;
    const truth = truthSel.value === 'truth';
    const canvas = (testid) => {
      const c = h('canvas', { dataset: { testid } });
      return [c, h('div', {}, h('div', { class: 'chart' }, c))];
    };
    const [xyC] = canvas('fig8');
    const [exC, exBox] = canvas('fig7-x');
    const [eyC, eyBox] = canvas('fig7-y');
    const [etC, etBox] = canvas('fig7-theta');
    const [vC, vBox] = canvas('fig9-v');
    const [wC, wBox] = canvas('fig9-omega');
    const xyBox = h('div', {}, h('div', { class: 'map-wrap', style: 'height:520px' }, xyC));
    figs.replaceChildren(
      h('h2', {}, `Fig. 8: paths in the XY plane (${truth ? 'true' : 'estimated'} positions), among the orchard's trees`),
      xyBox,
      h('h2', {}, 'Fig. 7: tracking error per state over time (robot frame, Eq. 5)'),
      h('div', { class: 'chart-row three' }, exBox, eyBox, etBox),
      h('h2', {}, 'Fig. 9: control inputs against the reference'),
      h('div', { class: 'chart-row' }, vBox, wBox),
      h('p', { class: 'hint' }, 'Drag to pan, Ctrl + wheel or pinch to zoom (Figs. 7 and 9 zoom together), double-click or “Reset zoom” for the whole trial.'),
    );
    const first = series[0];
    const pathPts = first.x_ref.map((x, i) => ({ x, y: first.y_ref[i], segment: first.segment[i] }));
    const ds = segmentDatasets(pathPts).map((d) => ({ ...d, label: d.label.replace('path', 'reference'), borderWidth: 3, borderColor: `${d.borderColor}88` }));
    if (orchard) ds.push(...orchardDatasets(orchard).datasets);
    rows.forEach((x, i) => {
      const s = series[i];
      const st = styleOf(x, rows);
      ds.push({
        label: label(x, rows),
        data: xy(truth ? s.x : s.x_est, truth ? s.y : s.y_est),
        showLine: true,
        pointRadius: 0,
        borderWidth: 1.2,
        borderColor: st.color,
        backgroundColor: st.color,
        borderDash: st.dash,
        legendGroup: groupOf(x),
        legendColor: runStyle(x.controller, 0).color,
        unit: 'm',
      });
    });
    const refit = () => !closed && fitEqual(xyChart, boundsOf(pathPts));
    const xyChart = mapChart(xyC, ds, { onResize: () => requestAnimationFrame(refit), name: 'Fig. 8: the paths in the XY plane among the trees' });
    xyChart.$reset = () => {
      xyChart.resetZoom('none');
      refit();
    };
    xyBox.append(chartTools(xyChart, `fig8-${ids.join('-')}`));
    charts.push(xyChart);
    requestAnimationFrame(refit);
    const per = (key) =>
      rows.map((x, i) => {
        const st = styleOf(x, rows);
        return {
          label: label(x, rows),
          color: st.color,
          dash: st.dash,
          group: groupOf(x),
          groupColor: runStyle(x.controller, 0).color,
          data: xy(series[i].t, series[i][key]),
        };
      });
    const ref = (key) => ({ label: 'reference', color: '#000', dash: [6, 4], width: 1, data: xy(first.t, first[key]) });
    const time = [
      [exC, exBox, 'fig7-x', { title: 'x_e', name: 'Fig. 7: x_e over time', yLabel: 'x_e [m]', unit: 'm', series: per('e_x') }],
      [eyC, eyBox, 'fig7-y', { title: 'y_e', name: 'Fig. 7: y_e over time', yLabel: 'y_e [m]', unit: 'm', series: per('e_y') }],
      [etC, etBox, 'fig7-theta', { title: 'θ_e', name: 'Fig. 7: θ_e over time', yLabel: 'θ_e [rad]', unit: 'rad', series: per('e_theta') }],
      [
        vC,
        vBox,
        'fig9-v',
        { title: 'v', name: 'Fig. 9: v command against the reference', yLabel: 'v [m/s]', unit: 'm/s', series: [...per('v_cmd'), ref('v_ref')] },
      ],
      [
        wC,
        wBox,
        'fig9-omega',
        { title: 'ω', name: 'Fig. 9: ω command against the reference', yLabel: 'ω [rad/s]', unit: 'rad/s', series: [...per('omega_cmd'), ref('omega_ref')] },
      ],
    ].map(([c, box, name, opts]) => {
      const chart = timeChart(c, opts);
      box.append(chartTools(chart, `${name}-${ids.join('-')}`));
      return chart;
    });
    linkX(time);
    charts.push(...time);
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
      const path = await get(`/paths/${data.trials[0].path_id}`).catch(() => null);
      if (path?.orchard_id != null) orchard = await get(`/orchards/${path.orchard_id}`).catch(() => null);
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
