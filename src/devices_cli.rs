//! `saccade devices`: the serial ports a mirror controller may be on.

use crate::error::Result;

pub fn devices_command() -> Result<()> {
    let ports = serialport::available_ports().unwrap_or_default();
    println!("serial ports (for --mirror serial:PATH):");
    if ports.is_empty() {
        println!("  none found");
    }
    for p in ports {
        let kind = match p.port_type {
            serialport::SerialPortType::UsbPort(u) => format!(
                "USB {:04x}:{:04x}{}",
                u.vid,
                u.pid,
                u.product.map(|s| format!(" {s}")).unwrap_or_default()
            ),
            serialport::SerialPortType::PciPort => "PCI".into(),
            serialport::SerialPortType::BluetoothPort => "Bluetooth".into(),
            serialport::SerialPortType::Unknown => "unknown".into(),
        };
        println!("  {}  ({kind})", p.port_name);
    }
    println!(
        "an emulated controller: `saccade emulate mirror --pty` prints its port\n\
         GenICam cameras: not supported by this build yet (the cameras are simulated)"
    );
    Ok(())
}
