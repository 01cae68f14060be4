//! A teacher's side of the grasp task's demonstrations on the bus:
//! requests in, demonstrations out ([`TeacherPorts`], used by `apprentice
//! teach grasp` and the simulated teacher), and the conversions between a
//! demonstration message and [`Demonstrated`].

use std::time::{Duration, Instant};

use apprentice_daemon::rt::monotonic_ns;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use nalgebra::Vector3;
use shm_schemas::{DemoRequest, GraspDemonstration, demo_status, services};

use crate::iedl::experiment::ExperimentError;
use crate::iedl::imitation::Demonstrated;

use super::{bus, port};

type Svc = ipc::Service;

/// The samples of a demonstration message (not yet checked).
pub fn demonstrated(d: &GraspDemonstration) -> Demonstrated {
    let s = d.samples_in_use();
    Demonstrated {
        t_s: s.iter().map(|x| x.t_s).collect(),
        p_m: s.iter().map(|x| Vector3::from(x.base_p_m)).collect(),
        opening: s.iter().map(|x| x.opening).collect(),
    }
}

/// A demonstration message of `d` answering `request_id` (at most
/// `MAX_DEMO_SAMPLES` samples: longer ones are refused).
pub fn demonstration_message(
    d: &Demonstrated,
    request_id: u64,
) -> Result<Box<GraspDemonstration>, String> {
    let n = d.t_s.len();
    if n > shm_schemas::MAX_DEMO_SAMPLES {
        return Err(format!(
            "{n} samples: a demonstration on the bus holds at most {}",
            shm_schemas::MAX_DEMO_SAMPLES
        ));
    }
    let mut m = Box::<GraspDemonstration>::default();
    m.stamp_ns = monotonic_ns();
    m.request_id = request_id;
    m.sample_count = n as u32;
    for (i, slot) in m.samples[..n].iter_mut().enumerate() {
        slot.t_s = d.t_s[i];
        slot.base_p_m = d.p_m.get(i).copied().unwrap_or_default().into();
        slot.opening = d.opening.get(i).copied().unwrap_or(0.0);
    }
    Ok(m)
}

/// What a teacher does with a request.
#[derive(Debug, Clone, PartialEq)]
pub enum Answer {
    /// This demonstration.
    Demonstrate(Demonstrated),
    /// Decline: the learner practises instead (or asks again).
    Decline,
}

/// A teacher's ports: demonstration requests in, demonstrations out. Each
/// request id is handed out once (the learner repeats open requests).
pub struct TeacherPorts {
    _node: Node<Svc>,
    requests: Subscriber<Svc, DemoRequest, ()>,
    answers: Publisher<Svc, GraspDemonstration, ()>,
    answered: std::collections::HashSet<u64>,
    seq: u64,
}

impl TeacherPorts {
    /// Attaches to `prefix` (None: the default).
    pub fn connect(prefix: Option<&str>) -> Result<Self, ExperimentError> {
        let prefix = super::handoff::effective_prefix(prefix);
        let config = services::bus_config(Some(&prefix)).map_err(bus)?;
        let name = format!("apprentice-teacher-{}", std::process::id());
        let node = services::node::<Svc>(&name, &config).map_err(bus)?;
        Ok(Self {
            requests: services::demo_request(&node)
                .map_err(bus)?
                .subscriber_builder()
                .create()
                .map_err(port("demonstration request subscriber"))?,
            answers: services::grasp_demonstration(&node)
                .map_err(bus)?
                .publisher_builder()
                .create()
                .map_err(port("demonstration publisher"))?,
            _node: node,
            answered: std::collections::HashSet::new(),
            seq: 0,
        })
    }

    /// The next request not yet answered, waiting at most `timeout`.
    pub fn next_request(
        &mut self,
        timeout: Duration,
    ) -> Result<Option<DemoRequest>, ExperimentError> {
        let start = Instant::now();
        loop {
            while let Some(r) = self
                .requests
                .receive()
                .map_err(port("receiving a demonstration request"))?
            {
                let r = *r;
                if r.request_id != 0 && !self.answered.contains(&r.request_id) {
                    return Ok(Some(r));
                }
            }
            if start.elapsed() >= timeout {
                return Ok(None);
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Answers `request` (once; a second answer to the same id is refused).
    pub fn answer(
        &mut self,
        request: &DemoRequest,
        answer: &Answer,
    ) -> Result<(), ExperimentError> {
        if !self.answered.insert(request.request_id) {
            return Err(ExperimentError::World(format!(
                "request {} is already answered",
                request.request_id
            )));
        }
        let mut m = match answer {
            Answer::Demonstrate(d) => {
                d.check()
                    .map_err(|e| ExperimentError::World(e.to_string()))?;
                demonstration_message(d, request.request_id).map_err(ExperimentError::World)?
            }
            Answer::Decline => {
                let mut m = Box::<GraspDemonstration>::default();
                m.request_id = request.request_id;
                m.status = demo_status::DECLINED;
                m
            }
        };
        self.seq += 1;
        m.seq = self.seq;
        m.stamp_ns = monotonic_ns();
        self.answers
            .send_copy(*m)
            .map(|_| ())
            .map_err(port("sending a demonstration"))
    }
}

/// A recorded demonstration file (`apprentice teach import` format) as a
/// grasp demonstration: it needs the gripper column (the hand opening).
pub fn from_recorded(d: &crate::lfd::demo::Demonstration) -> Result<Demonstrated, String> {
    let opening = d.gripper.clone().ok_or_else(|| {
        "the file has no gripper column: a grasp demonstration needs the hand opening (0 closed .. 1 open) per sample".to_string()
    })?;
    let out = Demonstrated {
        t_s: d.t_s.clone(),
        p_m: d.base_p_m.iter().map(|p| Vector3::from(*p)).collect(),
        opening,
    };
    out.check().map_err(|e| e.to_string())?;
    Ok(out)
}
