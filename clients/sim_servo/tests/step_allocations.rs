//! Proves that the servo's real-time path does not allocate: the dynamics
//! step, command handling and the fault injector's push / emit.

use apprentice_daemon::rt::alloc_counter::{
    CountingAllocator, count_allocations_in, step_heap_allocations,
};
use apprentice_sim_servo::dynamics::{Servo, ServoLimits, ServoParams};
use apprentice_sim_servo::fault::{Emission, FaultConfig, FaultInjector};
use shm_schemas::{JointCommand, JointCommandMode};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

#[test]
fn servo_step_commands_and_fault_injection_do_not_allocate() {
    let limits = ServoLimits::uniform(7, -2.0, 2.0, 2.0, 12.0);
    let mut servo = Servo::new(ServoParams::default(), limits, 7, &[0.0; 7]).unwrap();
    let faults = FaultConfig {
        latency_ns: 7_000_000,
        noise_std_rad: 0.001,
        drop_every: 5,
        seed: 3,
        freeze_after_ns: Some(8_000_000_000),
    };
    let mut injector = FaultInjector::new(faults, 1_000_000).unwrap();
    let before = step_heap_allocations();
    let mut published = 0;
    count_allocations_in(|| {
        for k in 0..10_000u64 {
            let now = k * 1_000_000;
            if k % 4 == 0 && k < 6_000 {
                let mut c = JointCommand {
                    stamp_ns: now,
                    seq: k + 1,
                    joint_count: 7,
                    mode: JointCommandMode::Position as u32,
                    ..JointCommand::default()
                };
                c.q_rad[0] = 1.5 * ((k / 1000) % 2) as f64;
                c.qd_ff_rad_s[1] = 0.1;
                let _ = servo.apply_command(&c, now);
                // A bad one too: the rejection path must not allocate either.
                c.joint_count = 3;
                let _ = servo.apply_command(&c, now);
            }
            servo.step(now);
            injector.push(servo.joint_state(now));
            if k % 4 == 0 && matches!(injector.emit(now), Emission::Publish(_)) {
                published += 1;
            }
        }
    });
    assert_eq!(step_heap_allocations() - before, 0);
    assert!(published > 1000, "{published}");
    assert!(servo.counters().watchdog_trips >= 1);
}
