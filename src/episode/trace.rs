//! The ego's trace of one episode as CSV (`mpcformer replay --trace`): per SUMO step the time,
//! the ego's state and control, the planner's status and time, the neighbour slots' ids, the
//! social norms per slot and the slots' neighbours' states.

use std::fmt::Write as _;
use std::path::Path;

use super::TraceStep;

/// The neighbour slots of a trace row, in the scene's order (slot 0, the ego, is left out).
const SLOTS: [&str; 6] = ["fv", "rv", "lfv", "lrv", "rfv", "rrv"];

/// The CSV text of `trace`: a header, then one line per step (`time_s,s_m,v_mps,y_m,psi_rad,
/// a_mps2,delta_rad,planner_status,plan_ms`, the six slots' ids, `norm_<slot>`, and
/// `<slot>_s_m,<slot>_v_mps,<slot>_y_m,<slot>_psi_rad` per slot, empty for an empty slot, and
/// last `lane`, the ego's lane as the metrics count lane changes ([`TraceStep::lane`]; empty off
/// every lane), so that readers need no lane geometry of their own).
pub fn trace_csv(trace: &[TraceStep]) -> String {
    let mut s = String::from(
        "time_s,s_m,v_mps,y_m,psi_rad,a_mps2,delta_rad,planner_status,plan_ms,fv,rv,lfv,lrv,rfv,rrv,norm_fv,norm_rv,norm_lfv,norm_lrv,norm_rfv,norm_rrv",
    );
    for slot in SLOTS {
        let _ = write!(s, ",{slot}_s_m,{slot}_v_mps,{slot}_y_m,{slot}_psi_rad");
    }
    s.push_str(",lane\n");
    for t in trace {
        let _ = write!(
            s,
            "{:.2},{:.4},{:.4},{:.4},{:.5},{:.4},{:.5},{},{:.3}",
            t.time_s, t.ego[0], t.ego[1], t.ego[2], t.ego[3], t.control[0], t.control[1], t.planner_status, t.plan_ms
        );
        for slot in &t.slots[1..] {
            let _ = write!(s, ",{}", slot.as_deref().unwrap_or(""));
        }
        for n in &t.social_norm[1..] {
            let _ = write!(s, ",{n:.4}");
        }
        for x in &t.neighbour_states[1..] {
            match x {
                Some(x) => write!(s, ",{:.4},{:.4},{:.4},{:.5}", x[0], x[1], x[2], x[3]),
                None => write!(s, ",,,,"),
            }
            .expect("writing to a String");
        }
        if t.lane != i32::MIN {
            let _ = write!(s, ",{}", t.lane);
        } else {
            s.push(',');
        }
        s.push('\n');
    }
    s
}

/// Writes [`trace_csv`] of `trace` to `file`.
pub fn write_trace(file: &Path, trace: &[TraceStep]) -> std::io::Result<()> {
    std::fs::write(file, trace_csv(trace))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::{Control, State};

    #[test]
    fn one_line_per_step_with_every_column_of_the_header() {
        let step = TraceStep {
            time_s: 1.0,
            ego: State::new(10.0, 15.0, 1.83, 0.0),
            control: Control::new(0.5, -0.01),
            slots: [None, Some("fv1".into()), None, None, None, None, None],
            social_norm: [0.0, 0.25, 0.0, 0.0, 0.0, 0.0, 0.0],
            neighbour_states: [None, Some(State::new(40.0, 14.0, 1.83, 0.0)), None, None, None, None, None],
            planner_status: "solved",
            plan_ms: 12.5,
            lane: 2,
        };
        let text = trace_csv(&[step]);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 2);
        assert_eq!(lines[0].split(',').count(), lines[1].split(',').count());
        assert!(lines[0].ends_with(",rrv_s_m,rrv_v_mps,rrv_y_m,rrv_psi_rad,lane"), "{}", lines[0]);
        assert!(lines[1].ends_with(",,,,,2"), "{}", lines[1]);
        assert!(lines[1].starts_with("1.00,10.0000,15.0000,1.8300,0.00000,0.5000,-0.01000,solved,12.500,fv1,,,,,,0.2500,0.0000,"), "{}", lines[1]);
        assert!(lines[1].contains(",40.0000,14.0000,1.8300,0.00000,,,,"), "{}", lines[1]);
    }
}
