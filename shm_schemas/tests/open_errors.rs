//! What iceoryx2 0.10 answers a peer that opens `apprentice/command` the
//! wrong way: the error names docs/SCHEMAS.md ("What iceoryx2 checks when a
//! peer opens a service") gives non-Rust clients to look for.

use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
use iceoryx2::service::builder::request_response::RequestResponseOpenError;
use shm_schemas::{CommandRequest, CommandResponse, services};

#[test]
fn the_wrong_pattern_or_type_on_command_is_refused_with_the_documented_errors() {
    let prefix = format!("test_openerr_{}_", std::process::id());
    let config = services::bus_config(Some(&prefix)).unwrap();
    let node = services::node::<ipc::Service>("daemon", &config).unwrap();
    // The daemon's side: the service as the contract defines it.
    let _command = services::command(&node).unwrap();
    let name = ServiceName::new(services::COMMAND).unwrap();

    // A service is identified by its name and its messaging pattern: the
    // same name as publish-subscribe is another service, which does not
    // exist (not IncompatibleMessagingPattern).
    let as_topic = node
        .service_builder(&name)
        .publish_subscribe::<CommandRequest>()
        .open();
    assert_eq!(
        as_topic.err(),
        Some(PublishSubscribeOpenError::DoesNotExist)
    );

    // Request-response with another payload type.
    let wrong_type = node
        .service_builder(&name)
        .request_response::<CommandResponse, CommandResponse>()
        .open();
    assert_eq!(
        wrong_type.err(),
        Some(RequestResponseOpenError::IncompatibleRequestOrResponseType)
    );
    // And the right types open.
    assert!(
        node.service_builder(&name)
            .request_response::<CommandRequest, CommandResponse>()
            .open()
            .is_ok()
    );
}
